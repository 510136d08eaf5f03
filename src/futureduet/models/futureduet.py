"""FutureDuet: VideoDiT + ActionDiT with shared joint attention, a separate wrist pathway, the
Task/Interaction States, the Duet Interface and the training-only auxiliary predictors.

Two verbs: `compute_loss(batch) -> dict` and `sample_actions(obs, num_steps, noise)`.
Forward structure (both verbs):
  1. prefill: the context main-view frame runs through every VideoDiT block alone (t = 0). Under
     the first-frame-causal mask context tokens attend only to themselves, so this equals the
     single masked pass; it also gives H^m (context tokens of block `adapters.task_feature_layer`)
     before the first joint block, which the Duet Interface needs (C_duet enters every ActionDiT
     block). Its per-block K/V are cached.
  2. wrist + states: H^w = E^w(wrist history), S_task = A_task(H^m), S_int = A_int(H^w),
     C_duet = A_duet([S_task; S_int]) (separate wrist pathway only).
  3. joint blocks: one attention call per block over [future video (training only); actions]
     queries and [context K/V; future video; actions] keys with the MoT mask (models/mot.py).
At inference step 3 runs N Euler steps of the action expert against the cached context K/V.

Legend: B batch, C latent channels, F latent frames (1 context + K future), L tokens, H horizon,
A action dim, V wrist views, D_v / D_a expert widths.
"""

from __future__ import annotations

import copy
import weakref
from contextlib import contextmanager

import torch
import torch.nn.functional as F
from torch import nn
from torch.utils.checkpoint import checkpoint

from futureduet.configs.schema import FutureDuetConfig
from futureduet.models import losses as L
from futureduet.models.action_dit import ActionDiT
from futureduet.models.action_init import init_action_from_video
from futureduet.models.adapters import DuetInterface, LearnedQueryAdapter
from futureduet.models.checkpoint import CheckpointMixin
from futureduet.models.codec import build_codec
from futureduet.models.dpt_decoder import DPTDecoder
from futureduet.models.flow import FlowSchedule, euler_integrate, interpolate
from futureduet.models.mot import cross_kv, expert_finish, expert_qkv, joint_attention, joint_mask, modulation
from futureduet.models.probes import AttentionProbe, KVIntervention
from futureduet.models.scene_keypoints import SceneKeypoints
from futureduet.models.tiling import main_region_mask, tile_views
from futureduet.models.validation import check_batch, check_observation
from futureduet.models.video_dit import VideoDiT
from futureduet.models.wrist_encoder import build_wrist_encoder
from futureduet.models.wrist_predictor import WristPredictor

LOSS_KEYS = ("total", "act", "rgb", "mask", "skeleton", "wrist")
AUXILIARY_PARTS = ("dpt_decoder", "wrist_predictor")  # plus the codec's decoder
# compile_sampling's compiled step per model, outside the module (deep copies and state dicts never
# see it; it goes with the model).
_COMPILED_VELOCITY: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class FutureDuet(CheckpointMixin, nn.Module):
    def __init__(self, cfg: FutureDuetConfig):
        super().__init__()
        self.cfg = cfg
        v = cfg.video
        self.codec = build_codec(cfg.codec)
        self.video_dit = VideoDiT(v)
        self.action_dit = ActionDiT(cfg.action, v.num_layers, cfg.action_dim, v.text_dim)
        # Proprioception: the current state only, one extra text-context token (Fast-WAM).
        self.proprio_proj = nn.Linear(cfg.state_dim, v.text_dim)
        self.schedule = FlowSchedule(cfg.loss.timestep_shift, cfg.loss.num_train_timesteps)
        self.wrist_encoder = self.task_adapter = self.interaction_adapter = self.duet_interface = None
        self.wrist_predictor = self.dpt_decoder = None
        a = cfg.adapters
        if cfg.separate_wrist:
            self.wrist_encoder = build_wrist_encoder(cfg.wrist)
            self.task_adapter = LearnedQueryAdapter(v.inner_dim, a.dim, a.num_task_tokens, a.num_heads, a.task_layers)
            self.interaction_adapter = LearnedQueryAdapter(
                self.wrist_encoder.out_dim, a.dim, a.num_int_tokens, a.num_heads, a.int_layers
            )
            self.duet_interface = DuetInterface(a.dim, cfg.action.hidden_dim, a.num_heads, a.duet_layers)
        if cfg.has_wrist_predictor:
            w = cfg.wrist
            if w.target == "latent":
                tokens, width = w.teacher.tokens_per_view, w.teacher.hidden_size
            else:
                p = w.rgb_patch_size
                tokens = w.rgb_target_frames * (w.rgb_target_size[0] // p) * (w.rgb_target_size[1] // p)
                width = 3 * p * p
            self.wrist_predictor = WristPredictor(
                self.wrist_encoder.out_dim, a.dim, w.predictor_dim, w.predictor_heads, w.predictor_layers,
                w.num_views, tokens, width,
            )
        if cfg.has_dpt:
            slots = cfg.codec.temporal_factor if cfg.samples_offsets else 0
            self.dpt_decoder = DPTDecoder(
                cfg.aux, v.inner_dim, "mask" in cfg.main_targets, "skeleton" in cfg.main_targets, slots
            )
        self.scene_keypoints = None
        if cfg.action.scene_keypoints:
            _, ph, pw = v.patch_size
            lh, lw = cfg.latent_size
            self.scene_keypoints = SceneKeypoints(v.inner_dim, cfg.action.scene_keypoints, cfg.action.hidden_dim,
                                                  (lh // ph, lw // pw))
        n = v.num_layers
        self._task_layer = cfg.adapters.task_feature_layer % n
        self._dpt_layers = tuple(i % n for i in cfg.aux.dpt_layers) if cfg.has_dpt else ()
        self.norm_stats: dict | None = None
        self.deployed = False
        self.gradient_checkpointing = False
        self._probe: AttentionProbe | None = None
        self._kv_edit: KVIntervention | None = None
        if v.pretrained_path and cfg.action.init_from_video:
            self.action_init_report = init_action_from_video(self.action_dit, self.video_dit)

    # ================================================================== shared pieces
    def active_loss_terms(self) -> tuple[str, ...]:
        c = self.cfg
        terms = ["act"]
        terms += [t for t in ("rgb", "mask", "skeleton") if t in c.main_targets]
        if c.has_wrist_predictor:
            terms.append("wrist")
        return tuple(terms)

    def _text_context(self, text_embeds, text_mask, state, keep_state=None) -> torch.Tensor:
        """[text (padding zeroed, as Fast-WAM); proprio token] -> (B, L+1, text_dim). keep_state:
        (B,) 0/1 per sample (training's state dropout); None keeps every sample's state."""
        text = text_embeds * text_mask.unsqueeze(-1).to(text_embeds.dtype)
        proprio = self.proprio_proj(state.to(text.dtype))
        if keep_state is not None:
            proprio = proprio * keep_state.to(proprio.dtype).unsqueeze(-1)
        return torch.cat([text, proprio.unsqueeze(1)], dim=1)

    def _blind(self, ctx_latents: torch.Tensor, wrist_images: torch.Tensor | None):
        """The blind control (action.blind_views): the named views' inputs as zeros. A constant
        input carries no information, so the action expert reads only what the rest gives it."""
        blind = self.cfg.action.blind_views
        if blind in ("main", "all"):
            ctx_latents = torch.zeros_like(ctx_latents)
        if blind in ("wrist", "all") and wrist_images is not None:
            wrist_images = torch.zeros_like(wrist_images)
        return ctx_latents, wrist_images

    def _prefill(self, ctx_latents: torch.Tensor, text_ctx: torch.Tensor):
        """Context frame(s) through all VideoDiT blocks. Returns per-block (k, v) of the context
        tokens, per-block cross-attention K/V of the text context, and H^m (B, Lc, D_v)."""
        vd = self.video_dit
        x = vd.patchify(ctx_latents)  # (B, Lc, D_v)
        b = x.shape[0]
        _, proj = vd.time(torch.zeros(b, 1, device=x.device), x.dtype)  # context is clean: t = 0
        rope = vd.rope(ctx_latents.shape, x.device)
        text_v = vd.text(text_ctx)
        kv, text_kv, h_m = [], [], None
        for i, blk in enumerate(vd.blocks):
            mods = modulation(blk, proj)
            q, k, v = expert_qkv(blk, x, mods, rope)
            kv.append((k, v))
            tkv = cross_kv(blk, text_v)
            text_kv.append(tkv)
            x = expert_finish(blk, x, F.scaled_dot_product_attention(q, k, v), mods, tkv)
            if i == self._task_layer:
                h_m = x
        return kv, text_kv, h_m

    def _states(self, h_m: torch.Tensor, wrist_images: torch.Tensor | None):
        """S_task, S_int, C_duet (None without a separate wrist pathway) and H^w."""
        if self.duet_interface is None:
            return None, None, None, None
        h_w = self.wrist_encoder(wrist_images)
        s_task = self.task_adapter(h_m)
        s_int = self.interaction_adapter(h_w)
        return s_task, s_int, self.duet_interface(s_task, s_int), h_w

    def _action_context(self, text_ctx: torch.Tensor, c_duet: torch.Tensor | None, h_m: torch.Tensor):
        """Cross-attention K/V of the action expert: [text; proprio; C_duet; scene keypoints]."""
        ctx = self.action_dit.text(text_ctx)
        if c_duet is not None:
            ctx = torch.cat([ctx, c_duet.to(ctx.dtype)], dim=1)
        if self.scene_keypoints is not None:
            ctx = torch.cat([ctx, self.scene_keypoints(h_m).to(ctx.dtype)], dim=1)
        return [cross_kv(blk, ctx) for blk in self.action_dit.blocks]

    def _joint_block(self, i, ctx_kv, fut, act, text_kv_i, act_kv_i):
        """One joint block. fut/act: (x, proj, rope) or None. Returns new x's and attention probs."""
        vb, ab = self.video_dit.blocks[i], self.action_dit.blocks[i]
        qs, ks, vs, mods = [], [ctx_kv[0]], [ctx_kv[1]], []
        for blk, stream in ((vb, fut), (ab, act)):
            if stream is None:
                mods.append(None)
                continue
            m = modulation(blk, stream[1])
            q, k, v = expert_qkv(blk, stream[0], m, stream[2])
            qs.append(q), ks.append(k), vs.append(v), mods.append(m)
        n_ctx = ctx_kv[0].shape[2]
        n_fut = fut[0].shape[1] if fut is not None else 0
        n_act = act[0].shape[1]
        mask = joint_mask(n_ctx, n_fut, n_act, qs[0].device) if n_fut else None  # no future: all allowed
        rows = slice(n_fut, n_fut + n_act) if self._probe is not None and self._probe.wants(i) else None
        # One expert's queries alone (sampling: actions only) are passed as they are, not copied by cat.
        q = qs[0] if len(qs) == 1 else torch.cat(qs, 2)
        out, probs = joint_attention(q, torch.cat(ks, 2), torch.cat(vs, 2), mask, rows)
        new_fut = None
        if fut is not None:
            new_fut = expert_finish(vb, fut[0], out[:, :, :n_fut], mods[0], text_kv_i)
        new_act = expert_finish(ab, act[0], out[:, :, n_fut:], mods[1], act_kv_i)
        if probs is not None:
            self._probe.record(i, probs[..., :n_ctx])
        return new_fut, new_act

    def _joint(self, ctx_kv, text_kv, act_kv, fut, act):
        """Run all joint blocks; returns final future/action tokens and the DPT features (one per
        entry of aux.dpt_layers, in that order: a block listed twice feeds two decoder inputs)."""
        feats = {}
        xf = fut[0] if fut is not None else None
        xa = act[0]
        for i in range(self.video_dit.num_layers):
            f = (xf, fut[1], fut[2]) if fut is not None else None
            a = (xa, act[1], act[2])
            if self.gradient_checkpointing and torch.is_grad_enabled():
                xf, xa = checkpoint(self._joint_block, i, ctx_kv[i], f, a, text_kv[i], act_kv[i], use_reentrant=False)
            else:
                xf, xa = self._joint_block(i, ctx_kv[i], f, a, text_kv[i], act_kv[i])
            if i in self._dpt_layers:
                feats[i] = xf
        return xf, xa, [feats[i] for i in self._dpt_layers]

    def _action_stream(self, noisy_actions: torch.Tensor, sigma: torch.Tensor):
        temb, proj = self.action_dit.time(self.schedule.timesteps(sigma), noisy_actions.dtype)
        x = self.action_dit.embed(noisy_actions)
        return (x, proj, self.action_dit.rope(x.shape[1])), temb

    def main_view_token_mask(self) -> torch.Tensor:
        """(Lc,) bool: which context tokens show the main camera (all, unless views are tiled)."""
        c = self.cfg
        hw = c.latent_size
        _, ph, pw = c.video.patch_size
        if c.wrist.pathway != "unified":
            return torch.ones(hw[0] // ph * hw[1] // pw, dtype=torch.bool)
        return main_region_mask(c.main_image_size, c.wrist.num_views, c.codec.spatial_factor * ph).flatten()

    def _offset_slots(self, offsets: torch.Tensor) -> torch.Tensor:
        """delta_k (B, K) raw-frame offsets -> (B, K) slot: which of latent frame k's folded frames."""
        if offsets.dtype.is_floating_point or offsets.dtype == torch.bool:
            raise TypeError(f"batch['aux_offsets'] must be an integer tensor of delta_k, got {offsets.dtype}")
        choices = torch.tensor(self.cfg.future_offset_choices, device=offsets.device)  # (K, T)
        hit = offsets.unsqueeze(-1) == choices  # (B, K, T)
        if not bool(hit.any(-1).all()):
            raise ValueError(f"batch['aux_offsets'] holds offsets outside the choices per future latent frame "
                             f"{self.cfg.future_offset_choices}: {offsets.tolist()}")
        return hit.int().argmax(-1)

    def _main_view_features(self, feats: list[torch.Tensor], frames: int):
        """Future tokens of the main view only, and their grid: the cached masks and skeletons cover
        the main camera, so with tiled (unified) views the wrist tiles must not reach the decoder."""
        c = self.cfg
        _, ph, pw = c.video.patch_size
        f = c.codec.spatial_factor
        grid = (c.main_image_size[0] // (f * ph), c.main_image_size[1] // (f * pw))
        if c.wrist.pathway != "unified":  # every token shows the main view (main_view_token_mask)
            return feats, grid
        keep = self.main_view_token_mask().to(feats[0].device)
        # (B, K*L, D) -> (B, K, L, D) -> main tokens (B, K*h'*w', D), row-major like patchify.
        return [x.unflatten(1, (frames, -1))[:, :, keep].flatten(1, 2) for x in feats], grid

    # ================================================================== training
    def training_predictions(self, batch: dict, generator: torch.Generator | None = None) -> dict:
        """The training graph's outputs and targets (compute_loss reduces them to losses)."""
        if self.deployed:
            raise RuntimeError("the training graph is gone: this model was deployed (auxiliary parts removed)")
        c = self.cfg
        check_batch(c, batch)
        lat = batch["video_latents"]
        b, dev = lat.shape[0], lat.device
        ctx, fut = lat[:, :, :1], lat[:, :, 1:]
        # Independent noise levels for the two flows (Fast-WAM); drawn on the CPU so a seeded
        # generator gives the same draws on any device.
        sig_v = self.schedule.sample_sigma(b, generator, "cpu").to(dev)
        sig_a = self.schedule.sample_sigma(b, generator, "cpu").to(dev)
        noise_v = torch.randn(fut.shape, generator=generator, device="cpu").to(dev, lat.dtype)
        noise_a = torch.randn(batch["actions"].shape, generator=generator, device="cpu").to(dev, lat.dtype)
        fut_noisy, v_target = interpolate(fut, noise_v, sig_v)
        act_noisy, a_target = interpolate(batch["actions"], noise_a, sig_a)

        keep_state = None
        if c.action.state_dropout > 0:  # drawn last, so a run without it keeps its random stream
            keep_state = (torch.rand(b, generator=generator, device="cpu") >= c.action.state_dropout).to(dev)
        text_ctx = self._text_context(batch["text_embeds"], batch["text_mask"], batch["state"], keep_state)
        ctx, wrist = self._blind(ctx, batch.get("wrist_images"))  # the future stays the target
        ctx_kv, text_kv, h_m = self._prefill(ctx, text_ctx)
        s_task, _, c_duet, h_w = self._states(h_m, wrist)
        act_kv = self._action_context(text_ctx, c_duet, h_m)

        vd = self.video_dit
        xf = vd.patchify(fut_noisy)
        f_temb, f_proj = vd.time(self.schedule.timesteps(sig_v)[:, None], xf.dtype)
        cos, sin = vd.rope(lat.shape, dev)
        n_ctx = ctx_kv[0][0].shape[2]
        fut_stream = (xf, f_proj, (cos[:, n_ctx:], sin[:, n_ctx:]))
        act_stream, a_temb = self._action_stream(act_noisy, sig_a)
        xf, xa, feats = self._joint(ctx_kv, text_kv, act_kv, fut_stream, act_stream)

        out = {
            "action_pred": self.action_dit.head(xa, a_temb), "action_target": a_target, "sigma_action": sig_a,
            "video_pred": vd.head(xf, f_temb, fut.shape[2], c.latent_size), "video_target": v_target,
            "sigma_video": sig_v, "maps": {}, "wrist_pred": None,
        }
        if self.dpt_decoder is not None:
            feats, grid = self._main_view_features(feats, fut.shape[2])
            slots = self._offset_slots(batch["aux_offsets"]) if c.samples_offsets else None
            out["maps"] = self.dpt_decoder(feats, fut.shape[2], grid, slots)
        if self.wrist_predictor is not None:
            # sg[S_task]: the wrist objective must not update the main stream through its conditioning.
            out["wrist_pred"] = self.wrist_predictor(h_w, s_task.detach())
        return out

    def compute_loss(self, batch: dict, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Every loss term by name (terms the config switches off are zero) and their weighted total."""
        c = self.cfg
        p = self.training_predictions(batch, generator)
        dev = p["action_pred"].device
        out = dict.fromkeys(LOSS_KEYS, p["action_pred"].new_zeros(()))
        out["act"] = L.flow_action_loss(
            p["action_pred"], p["action_target"], self.schedule.weight(p["sigma_action"]), batch["action_mask"]
        )
        fut_valid = batch["video_frame_mask"][:, 1:]
        if "rgb" in c.main_targets:
            out["rgb"] = L.flow_video_loss(
                p["video_pred"], p["video_target"], self.schedule.weight(p["sigma_video"]), fut_valid,
                self._rgb_spatial_mask(dev),
            )
        a, maps = c.aux, p["maps"]
        if "mask" in maps:
            valid = batch["aux_mask_valid"] & fut_valid[:, :, None]
            out["mask"] = L.focal_tversky_loss(
                maps["mask"], batch["aux_masks"], valid, a.focal_tversky_alpha, a.focal_tversky_beta,
                a.focal_tversky_gamma, a.smooth,
            )
        if "skeleton" in maps:
            valid = (batch["aux_skeleton_valid"] & fut_valid)[:, :, None].expand(-1, -1, a.skeleton_channels)
            out["skeleton"] = L.focal_dice_loss(maps["skeleton"], batch["aux_skeletons"], valid, a.focal_dice_gamma, a.smooth)
        if p["wrist_pred"] is not None:
            target, mask = self._wrist_target(batch)
            out["wrist"] = L.masked_l1_loss(p["wrist_pred"], target, mask)
        lw = c.loss
        out["total"] = (
            out["act"] + lw.lambda_rgb * out["rgb"] + lw.lambda_mask * out["mask"]
            + lw.lambda_ske * out["skeleton"] + lw.lambda_wrist * out["wrist"]
        )
        return out

    def _rgb_spatial_mask(self, device) -> torch.Tensor | None:
        """Unified pathway with wrist target 'none': the wrist tiles are left out of the RGB loss."""
        c = self.cfg
        if c.wrist.pathway == "unified" and c.wrist.target == "none":
            return main_region_mask(c.main_image_size, c.wrist.num_views, c.codec.spatial_factor).to(device)
        return None

    def _wrist_target(self, batch: dict) -> tuple[torch.Tensor, torch.Tensor]:
        w = self.cfg.wrist
        if w.target == "latent":
            return batch["wrist_latents"], batch["wrist_latent_mask"]
        p = w.rgb_patch_size
        rgb = batch["wrist_rgb"]  # (B, V, T, 3, h, w) -> (B, V, T*h'*w', 3*p*p)
        tokens = rgb.unfold(-2, p, p).unfold(-2, p, p)  # (B, V, T, 3, h', w', p, p)
        tokens = tokens.permute(0, 1, 2, 4, 5, 3, 6, 7).flatten(5).flatten(2, 4)
        per_frame = (w.rgb_target_size[0] // p) * (w.rgb_target_size[1] // p)
        mask = batch["wrist_rgb_mask"].repeat_interleave(per_frame, dim=2)
        return tokens, mask

    # ================================================================== inference
    def encode_observation(self, obs: dict) -> torch.Tensor:
        """Main view (tiled with the current wrist frames when unified) -> context latents (B, C, 1, h, w)."""
        main = obs["main_images"]
        if self.cfg.wrist.pathway == "unified":
            main = tile_views(main, obs["wrist_images"][:, :, -1])
        return self.codec.encode(main.unsqueeze(2))

    @torch.no_grad()
    def sample_actions(self, obs: dict, num_steps: int | None = None, noise: torch.Tensor | None = None) -> torch.Tensor:
        """Normalised action chunk (B, H, A) by Euler integration of the action flow from noise."""
        c = self.cfg
        check_observation(c, obs)
        num_steps = num_steps or c.num_inference_steps
        ctx, wrist = self._blind(self.encode_observation(obs), obs.get("wrist_images"))
        b, dev = ctx.shape[0], ctx.device
        text_ctx = self._text_context(obs["text_embeds"], obs["text_mask"], obs["state"])
        ctx_kv, text_kv, h_m = self._prefill(ctx, text_ctx)
        if self._kv_edit is not None:
            ctx_kv = self._kv_edit.apply(ctx_kv, self.main_view_token_mask().to(dev))
        _, _, c_duet, _ = self._states(h_m, wrist)
        act_kv = self._action_context(text_ctx, c_duet, h_m)
        if noise is None:
            noise = torch.randn(b, c.horizon, c.action_dim, device=dev)
        elif tuple(noise.shape) != (b, c.horizon, c.action_dim):
            raise ValueError(f"noise must be {(b, c.horizon, c.action_dim)}, got {tuple(noise.shape)}")

        step = _COMPILED_VELOCITY.get(self)
        if step is None or self._probe is not None:  # the probe records from Python: eager only
            step = FutureDuet._velocity

        def velocity(x, sigma):
            v = step(self, x, sigma, ctx_kv, text_kv, act_kv)
            if self._probe is not None:
                self._probe.next_step()
            return v

        sigmas = self.schedule.inference_sigmas(num_steps, device=dev)
        return euler_integrate(velocity, noise.to(dev, ctx.dtype), sigmas)

    def _velocity(self, x, sigma, ctx_kv, text_kv, act_kv) -> torch.Tensor:
        """One Euler step's action-flow velocity against the cached context, text and Duet K/V."""
        stream, temb = self._action_stream(x, sigma)
        _, xa, _ = self._joint(ctx_kv, text_kv, act_kv, None, stream)
        return self.action_dit.head(xa, temb)

    def compile_sampling(self, enabled: bool = True) -> FutureDuet:
        """torch.compile (inductor) the per-Euler-step pass of `sample_actions` (the action expert over
        the cached context K/V; the prefill, wrist pathway and Duet Interface run once per call and stay
        eager). Opt-in: on the tiny preset (CPU, 1 thread) it took ~60 s to compile on a loaded 2-core
        machine and then made a call 1.7x faster, close to eager (max abs difference ~5e-7), not equal
        bit for bit (docs/performance.md). Recompiles for another batch size or dtype. Not kept by
        `deploy()` or deep copies: compile the copy you run."""
        if enabled:
            # The plain function, not the bound method: the value must not keep its key alive.
            _COMPILED_VELOCITY[self] = torch.compile(FutureDuet._velocity, dynamic=False)
        else:
            _COMPILED_VELOCITY.pop(self, None)
        return self

    # ================================================================== deployment & diagnostics
    def deploy(self, inplace: bool = False) -> FutureDuet:
        """The pruned inference model: no VAE decoder, DPT decoder/heads, wrist predictor or teacher
        (except where the teacher IS the deployed wrist encoder). Copies unless inplace=True."""
        m = self if inplace else copy.deepcopy(self)
        for name in AUXILIARY_PARTS:
            setattr(m, name, None)
        m.codec.drop_decoder()
        m.deployed = True
        # requires_grad is left as it is: sampling runs under no_grad anyway, and flipping it would
        # switch nn.TransformerEncoderLayer to its fused fast path (different rounding), breaking the
        # "identical outputs before and after pruning" guarantee.
        return m.eval()

    @contextmanager
    def capture_attention(self, layers: tuple[int, ...] = (-2, -1)):
        """Record action-query -> context-video attention of the given joint blocks during sampling."""
        n = self.video_dit.num_layers
        self._probe = AttentionProbe(tuple(i % n for i in layers))
        try:
            yield self._probe
        finally:
            self._probe = None

    @contextmanager
    def intervene_kv(self, token_index: torch.Tensor, layers: tuple[int, ...] | None = None):
        """Replace the K/V of the given context (main-view) tokens by the mean main-view K/V."""
        n = self.video_dit.num_layers
        sel = tuple(i % n for i in layers) if layers is not None else tuple(range(n))
        self._kv_edit = KVIntervention(token_index, sel)
        try:
            yield self._kv_edit
        finally:
            self._kv_edit = None

    def parameter_counts(self) -> dict[str, int]:
        parts = ["codec", "video_dit", "action_dit", "proprio_proj", "wrist_encoder", "task_adapter",
                 "interaction_adapter", "duet_interface", "wrist_predictor", "dpt_decoder"]
        counts = {p: sum(x.numel() for x in getattr(self, p).parameters()) for p in parts if getattr(self, p) is not None}
        counts["total"] = sum(x.numel() for x in self.parameters())
        return counts
