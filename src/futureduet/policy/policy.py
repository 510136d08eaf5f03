"""`Policy`: a deployed FutureDuet checkpoint behind `reset()` / `infer(obs) -> {"actions"}`.

    policy = Policy.from_pretrained("runs/tiny/checkpoint")   # config.json, model.safetensors, ...
    policy.reset()                                           # new episode
    out = policy.infer({"observation/image": img, "observation/wrist_image": wrist,
                        "observation/state": state, "prompt": "open the drawer"})
    out["actions"]                                           # float32 (horizon, action_dim), raw units

What `infer` does, in the training pipeline's conventions (docs/interfaces.md):
1. validates the observation against `metadata["input_spec"]` (keys, shapes, dtypes, finite);
2. preprocesses images (`policy/preprocessing.py`) and appends the wrist frames to the episode
   history (last `wrist.history` frames, oldest first, edge-padded at the episode start);
3. normalises the state with the checkpoint's `norm_stats.json`, looks the prompt up in the
   prompt cache, and calls `model.sample_actions(obs, num_steps=cfg.num_inference_steps)`;
4. un-normalises the chunk.
A state whose normalised value is not finite is refused (`ObservationError` naming the key), and a
chunk that comes out non-finite (inputs far outside anything the model has seen overflow inside
it) raises `NonFiniteActionsError` instead of being returned: no caller ever receives NaN/inf.
`observe(obs)` does steps 1-2 only (a frame executed between re-plans). A new prompt starts a new
episode automatically (clients that never call reset, e.g. plain openpi clients, switch tasks that
way); otherwise call `reset()`.

Sessions: `new_session()` returns a Policy with its own episode history and noise generator that
shares the model, normaliser and prompt cache; the server creates one per connection.
The flow's initial noise comes from a per-session generator seeded with `seed`, so a session's
actions are reproducible given its observation sequence.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from futureduet.configs import FutureDuetConfig
from futureduet.policy.history import EpisodeHistory, history_contract
from futureduet.policy.preprocessing import preprocess_images
from futureduet.policy.spec import (
    MAIN_IMAGE_KEY,
    MAX_PROMPT_CHARS,
    PROMPT_KEY,
    STATE_KEY,
    build_input_spec,
    num_wrist_inputs,
    wrist_policy_keys,
)
from futureduet.policy.text import PromptCache, default_encoder_factory
from futureduet.policy.validation import NonFiniteActionsError, ObservationError, validate_observation

log = logging.getLogger("futureduet.policy")


@dataclass
class _Shared:
    """Everything sessions share: weights, normaliser, prompt cache, spec, a lock for the model."""

    cfg: FutureDuetConfig
    model: torch.nn.Module
    normalizer: Any  # futureduet.data.normalization.Normalizer or None (identity)
    prompts: PromptCache
    device: torch.device
    input_spec: dict
    metadata: dict
    num_steps: int
    model_lock: threading.Lock


class Policy:
    """One policy session (episode state) over a shared deployed model."""

    def __init__(self, shared: _Shared, seed: int = 0):
        self._s = shared
        cfg = shared.cfg
        self._wrist_keys = wrist_policy_keys(num_wrist_inputs(cfg))
        stride = int(getattr(cfg.wrist, "history_stride", 1))
        norm = shared.normalizer
        state_fn = (lambda s: norm.normalize("state", np.asarray(s, np.float32))) if (
            norm is not None and "state" in norm) else None
        # query_gap: a query-only client executes the published replan_steps per query (history.py).
        self._history = EpisodeHistory(len(self._wrist_keys), cfg.wrist.history, stride,
                                       query_gap=int(cfg.replan_steps), state_fn=state_fn)
        self._seed = seed
        self._generator = torch.Generator(device="cpu").manual_seed(seed)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_model(
        cls,
        model: torch.nn.Module,
        cfg: FutureDuetConfig,
        norm_stats: dict | None = None,
        *,
        text_encoder: Any = None,
        device: str | torch.device | None = None,
        any_image_size: bool = False,
        num_steps: int | None = None,
        seed: int = 0,
        extra_metadata: dict | None = None,
        max_prompt_chars: int = MAX_PROMPT_CHARS,
        compile: bool = False,
    ) -> Policy:
        """`compile=True` compiles the model's per-Euler-step pass with inductor
        (`FutureDuet.compile_sampling`): the first `infer` pays the compile (~1 min for tiny on a
        2-core CPU), later calls are ~1.7-2.2x faster and agree with eager within ~1e-6, not bit
        for bit (docs/performance.md). Off by default for that reason."""
        device = torch.device(device or ("cuda" if torch.cuda.is_available() else "cpu"))
        model = model.to(device).eval()
        if compile:
            if not hasattr(model, "compile_sampling"):
                raise TypeError(f"compile=True needs a FutureDuet model; got {type(model).__name__}")
            model.compile_sampling()
        normalizer = None
        if norm_stats is not None:
            from futureduet.data.normalization import Normalizer

            normalizer = Normalizer.from_dict(norm_stats)
            for key, dim in (("action", cfg.action_dim), ("state", cfg.state_dim)):
                if key in normalizer and normalizer.dim(key) != dim:
                    raise ValueError(
                        f"norm_stats['{key}'] has {normalizer.dim(key)} dims; the config says {dim}"
                    )
        else:
            log.warning("checkpoint has no norm_stats.json: actions and state are used un-normalised")
        factory: Callable[[], Any] = (
            (lambda: text_encoder) if text_encoder is not None else default_encoder_factory(cfg)
        )
        prompts = PromptCache(factory, cfg.text_len, cfg.video.text_dim, device)
        spec = build_input_spec(cfg, any_image_size=any_image_size, max_prompt_chars=max_prompt_chars)
        steps = int(num_steps or cfg.num_inference_steps)
        metadata = {
            "model": "futureduet",
            "config_name": cfg.name,
            "input_spec": spec,
            "action_shape": [int(cfg.horizon), int(cfg.action_dim)],
            "action_dim": int(cfg.action_dim),
            "state_dim": int(cfg.state_dim),
            "horizon": int(cfg.horizon),
            "replan_steps": int(cfg.replan_steps),
            "num_inference_steps": steps,
            "wrist_pathway": cfg.wrist.pathway,
            "wrist_history": int(cfg.wrist.history),
            "camera_keys": {
                MAIN_IMAGE_KEY: cfg.main_camera_key,
                **dict(zip(wrist_policy_keys(num_wrist_inputs(cfg)), cfg.wrist_camera_keys)),
            },
            "normalized": norm_stats is not None,
            "protocol": "openpi-websocket msgpack-numpy",
            "extensions": ["control/reset", "control/observe_only"],
            "history_contract": history_contract(cfg),
            "compiled_sampling": bool(compile),
            **(extra_metadata or {}),
        }
        shared = _Shared(cfg, model, normalizer, prompts, device, spec, metadata, steps, threading.Lock())
        return cls(shared, seed=seed)

    @classmethod
    def from_pretrained(cls, checkpoint_dir: str | Path, *, verify: bool = True, **kwargs) -> Policy:
        """Load a checkpoint written by `FutureDuet.save_pretrained` (deployed or not); `verify=False`
        skips the weight files' sha256 check (see models/checkpoint.py)."""
        from futureduet.models.futureduet import FutureDuet

        path = Path(checkpoint_dir)
        for name in ("config.json", "model.safetensors"):
            if not (path / name).is_file():
                raise FileNotFoundError(f"{path} is not a FutureDuet checkpoint: {name} is missing")
        meta = json.loads((path / "meta.json").read_text()) if (path / "meta.json").is_file() else {}
        model = FutureDuet.from_pretrained(path, verify=verify)
        cfg = getattr(model, "cfg", None)
        if not isinstance(cfg, FutureDuetConfig):
            cfg = FutureDuetConfig.from_dict(json.loads((path / "config.json").read_text()))
        norm_stats = getattr(model, "norm_stats", None)
        if norm_stats is None and (path / "norm_stats.json").is_file():
            norm_stats = json.loads((path / "norm_stats.json").read_text())
        if not getattr(model, "deployed", meta.get("deployed", False)):
            model = model.deploy(
                inplace=True
            )  # drop training-only heads (VAE decoder, DPT, teacher, predictor)
        extra = {
            "checkpoint": str(path.resolve()),
            "checkpoint_meta": meta,
            **kwargs.pop("extra_metadata", {}),
        }
        return cls.from_model(model, cfg, norm_stats, extra_metadata=extra, **kwargs)

    def new_session(self, seed: int | None = None) -> Policy:
        """A fresh episode state sharing this policy's model (one per server connection)."""
        return Policy(self._s, seed=self._seed if seed is None else seed)

    # ------------------------------------------------------------------ properties
    @property
    def config(self) -> FutureDuetConfig:
        return self._s.cfg

    @property
    def metadata(self) -> dict:
        return self._s.metadata

    @property
    def input_spec(self) -> dict:
        return self._s.input_spec

    @property
    def episode_steps(self) -> int:
        """Observations recorded in the current episode."""
        return self._history.steps

    # ------------------------------------------------------------------ episode API
    def reset(self) -> None:
        self._history.client_used_extension()  # the client says when episodes start
        self._new_episode()

    def expect_query_only(self) -> None:
        """Until it resets or observes, treat this session's client as openpi's examples drive
        a server: one frame per `replan_steps` executed actions, never a reset (history.py)."""
        self._history.expect_query_only()

    def _new_episode(self) -> None:
        self._history.reset()
        self._generator.manual_seed(self._seed)

    def observe(self, obs: dict) -> None:
        """Record one step's observation without planning."""
        obs = validate_observation(obs, self._observe_spec(obs))
        obs.pop("control/observe_only", None)
        self._history.client_used_extension()
        self._record(obs)

    def infer(self, obs: dict) -> dict:
        if obs.get("control/observe_only") is True:  # same meaning as over the websocket
            self.observe(obs)
            return {"observed": True}
        return Policy.infer_many([self], [obs])[0]

    @staticmethod
    def infer_many(sessions: list[Policy], observations: list[dict], *, return_errors: bool = False) -> list:
        """`infer` for several sessions of one model in one batched `sample_actions` call (episodes
        run side by side, `eval sim --batch`): each session records its observation and draws its
        noise from its own generator exactly as `infer` does, so its chunk equals the one `infer`
        returns up to the rounding of a batched matmul. Observations whose inputs differ in shape
        (prompts of other lengths) go in separate calls. Every observation must be a query. With
        `return_errors`, a session whose observation is refused (or whose chunk is non-finite) gets
        its exception in its place of the list and the others are answered; otherwise it raises."""
        if len(sessions) != len(observations) or not sessions:
            raise ValueError(f"infer_many needs one observation per session (got {len(sessions)} sessions, "
                             f"{len(observations)} observations)")
        shared = sessions[0]._s
        if any(p._s is not shared for p in sessions):
            raise ValueError("infer_many batches sessions of one model; these come from different policies")
        cfg = shared.cfg
        n = len(sessions)
        inputs: list = [None] * n
        noises: list = [None] * n
        replies: list = [None] * n
        for i, (p, obs) in enumerate(zip(sessions, observations)):
            if obs.get("control/observe_only") is True:
                raise ValueError("infer_many plans only; call observe() for an observe_only frame")
            try:
                inputs[i] = p.prepare(obs)
            except Exception as e:
                if not return_errors:
                    raise
                replies[i] = e
                continue
            noises[i] = torch.randn((1, cfg.horizon, cfg.action_dim), generator=p._generator)
        groups: dict[tuple, list[int]] = {}
        for i, x in enumerate(inputs):
            if x is not None:
                groups.setdefault(tuple((k, tuple(v.shape), v.dtype) for k, v in sorted(x.items())), []).append(i)
        chunks: list[np.ndarray | None] = [None] * n
        with shared.model_lock, torch.inference_mode():
            for rows in groups.values():
                batch = {k: torch.cat([inputs[i][k] for i in rows]) for k in inputs[rows[0]]}
                noise = torch.cat([noises[i] for i in rows]).to(shared.device)
                out = shared.model.sample_actions(batch, num_steps=shared.num_steps, noise=noise)
                for j, i in enumerate(rows):
                    chunks[i] = out[j].float().cpu().numpy()  # (H, A), normalised
        for i, actions in enumerate(chunks):
            if actions is None:  # refused above
                continue
            if shared.normalizer is not None and "action" in shared.normalizer:
                actions = shared.normalizer.unnormalize("action", actions)
            actions = np.asarray(actions, dtype=np.float32)
            if not np.isfinite(actions).all():
                which = f" (session {i} of {n})" if n > 1 else ""
                err = NonFiniteActionsError(
                    f"the model produced {int((~np.isfinite(actions)).sum())} non-finite action value(s) for this "
                    f"observation{which} (inputs far outside the training range?); no actions were returned"
                )
                if not return_errors:
                    raise err
                replies[i] = err
                continue
            replies[i] = {"actions": actions}
        return replies

    def prepare(self, obs: dict) -> dict[str, torch.Tensor]:
        """Validate and record one observation; return the model's input tensors for it (what
        `infer` samples from). For diagnostics that run the model themselves."""
        obs = validate_observation(obs, self._s.input_spec)
        state = self._normalised_state(obs)  # before _record: a refused observation leaves no trace
        self._record(obs, query=True)
        return self._model_inputs(obs, state)

    @property
    def model(self) -> torch.nn.Module:
        return self._s.model

    # ------------------------------------------------------------------ internals
    def _observe_spec(self, obs: dict) -> dict:
        # observe() may omit the prompt; images and state are still required.
        if PROMPT_KEY in obs:
            return self._s.input_spec
        return {k: v for k, v in self._s.input_spec.items() if k != PROMPT_KEY}

    def _record(self, obs: dict, query: bool = False) -> None:
        prompt = obs.get(PROMPT_KEY)
        if prompt is not None and self._history.prompt is not None and prompt != self._history.prompt:
            log.info("new prompt: starting a new episode")
            self._new_episode()
        if obs.pop("control/reset", False):
            self.reset()
        elif query and self._history.starts_new_episode(obs.get(STATE_KEY)):
            log.info("state back at a start pose: starting a new episode")
            self._new_episode()
        cfg = self._s.cfg
        main = preprocess_images(obs[MAIN_IMAGE_KEY], cfg.main_image_size)
        wrist = [preprocess_images(obs[k], cfg.wrist.image_size) for k in self._wrist_keys]
        self._history.push(main, wrist, query=query, state=obs.get(STATE_KEY))
        if prompt is not None:
            self._history.prompt = prompt

    def _normalised_state(self, obs: dict) -> np.ndarray:
        s = self._s
        state = np.asarray(obs[STATE_KEY], dtype=np.float32)
        if s.normalizer is not None and "state" in s.normalizer:
            with np.errstate(over="ignore", invalid="ignore"):  # overflow is reported just below
                state = np.asarray(s.normalizer.normalize("state", state), dtype=np.float32)
        if not np.isfinite(state).all():
            bad = np.flatnonzero(~np.isfinite(state)).tolist()
            raise ObservationError(
                STATE_KEY, f"normalised value is not finite at index {bad[:5]} (out of range for norm_stats.json)"
            )
        return state

    def _model_inputs(self, obs: dict, state: np.ndarray) -> dict[str, torch.Tensor]:
        s, cfg = self._s, self._s.cfg
        embeds, mask = s.prompts.get(obs[PROMPT_KEY])
        out = {
            "main_images": self._history.main[None].to(s.device),  # (1, 3, H, W)
            "state": torch.tensor(state)[None].to(s.device),  # (1, state_dim); copies the read-only buffer
            "text_embeds": embeds[None],  # (1, L, text_dim)
            "text_mask": mask[None],  # (1, L)
        }
        if cfg.wrist.pathway != "none" and self._wrist_keys:
            out["wrist_images"] = self._history.wrist_stack()[None].to(s.device)  # (1, V, T, 3, h, w)
        return out
