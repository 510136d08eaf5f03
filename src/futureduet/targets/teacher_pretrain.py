"""Pretraining the embedded benchmark's small V-JEPA-style wrist teacher (`futureduet teacher pretrain`).

The paper's teacher is a frozen, self-supervised V-JEPA 2.1 encoder. Its weights cannot be used
here, and a random network is not a teacher, so for the embedded path we train one with the JEPA
objective on the benchmark's own wrist videos, then freeze it:

- model: transformers `VJEPA2Model` at the config's tiny sizes (`models/teacher.tiny_vjepa2_config`),
  whose encoder is the context encoder and whose predictor predicts masked tokens;
- target encoder: an exponential moving average (EMA) of the context encoder (no gradient), its
  outputs layer-normalised, as in V-JEPA;
- masking: per step one random spatial block of the token grid, repeated through time ("tube"
  masking), covering `mask_ratio` of the tokens; the context encoder sees only the unmasked
  tokens (we run its layers on the kept tokens with their RoPE positions, rather than
  transformers' default of encoding everything and masking afterwards, which would leak the
  targets into the context);
- loss: L1 between predicted and target features at the masked tokens (V-JEPA's choice).
Clips are the same clips the cache encodes: `frames_per_clip` wrist frames spaced
`horizon // frames_per_clip` apart, at `wrist.image_size`, normalised as `VideoTeacher` does.
The EMA encoder is saved with `save_pretrained` (the form `build_teacher` loads) together with
`futureduet_teacher.json`, which records the data it saw and its held-out loss before/after.
"""

from __future__ import annotations

import copy
import json
import math
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from futureduet.data.lerobot_dataset import LeRobotDataset
from futureduet.data.transforms import to_model_images
from futureduet.targets.teacher_settings import PretrainSettings

_MEAN = torch.tensor((0.485, 0.456, 0.406)).view(1, 1, 3, 1, 1)
_STD = torch.tensor((0.229, 0.224, 0.225)).view(1, 1, 3, 1, 1)


class WristClips:
    """All wrist frames of the given datasets in memory (uint8), sampled as teacher clips."""

    def __init__(self, cfg, data_dirs, max_episodes: int | None = None):
        self.cfg = cfg
        t = cfg.wrist.teacher
        self.step = max(1, cfg.horizon // t.frames_per_clip)
        self.n = t.frames_per_clip
        self.videos: list[np.ndarray] = []
        self.sources = []
        keys = list(cfg.wrist_camera_keys[: max(1, cfg.wrist.num_views)])
        for d in data_dirs:
            ds = LeRobotDataset(d, frame_cache=0)
            ds.require(keys)
            eps = ds.episodes[:max_episodes] if max_episodes else ds.episodes
            for e in eps:
                for k in keys:
                    self.videos.append(ds.frames(e.index, k))
            self.sources.append({"dataset": str(Path(d).resolve()), "fingerprint": ds.fingerprint(),
                                 "episodes": len(eps), "cameras": keys})
        if not self.videos:
            raise ValueError("no wrist videos found")

    def sample(self, batch: int, gen: torch.Generator) -> torch.Tensor:
        """(B, T, 3, C, C) teacher input (ImageNet-normalised, crop_size)."""
        clips = []
        for _ in range(batch):
            v = self.videos[int(torch.randint(len(self.videos), (1,), generator=gen))]
            t0 = int(torch.randint(len(v), (1,), generator=gen))
            idx = np.minimum(t0 + self.step * np.arange(self.n), len(v) - 1)
            clips.append(to_model_images(v[idx], self.cfg.wrist.image_size))
        x = torch.stack(clips)  # (B, T, 3, h, w) in [-1, 1]
        c = self.cfg.wrist.teacher.crop_size
        if x.shape[-2:] != (c, c):
            b, t = x.shape[:2]
            x = F.interpolate(x.flatten(0, 1), size=(c, c), mode="bilinear", antialias=True, align_corners=False)
            x = x.view(b, t, 3, c, c)
        return ((x + 1) / 2 - _MEAN) / _STD


def tube_mask(grid: tuple[int, int, int], ratio: float, gen: torch.Generator) -> tuple[torch.Tensor, torch.Tensor]:
    """(context indices, target indices) over T'*gh*gw tokens: one random spatial block, all times."""
    tq, gh, gw = grid
    area = max(1, min(gh * gw - 1, round(ratio * gh * gw)))
    h = int(torch.randint(max(1, math.ceil(area / gw)), min(gh, area) + 1, (1,), generator=gen))
    w = max(1, min(gw, round(area / h)))
    y = int(torch.randint(0, gh - h + 1, (1,), generator=gen))
    x = int(torch.randint(0, gw - w + 1, (1,), generator=gen))
    spatial = torch.zeros(gh, gw, dtype=torch.bool)
    spatial[y : y + h, x : x + w] = True
    masked = spatial.flatten().repeat(tq)
    ids = torch.arange(tq * gh * gw)
    return ids[~masked], ids[masked]


def context_encode(model, x: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
    """Encode only the context tokens (with their own RoPE positions); returns full-length (B, N, D)
    states with the context tokens in place, which is what the predictor's gather expects."""
    enc = model.encoder
    tok = enc.embeddings(x)  # (B, N, D)
    b, n, d = tok.shape
    pos = ctx.unsqueeze(0).expand(b, -1).to(x.device)
    h = torch.gather(tok, 1, pos.unsqueeze(-1).expand(-1, -1, d))
    for layer in enc.layer:
        h = layer(h, pos)[0]
    h = enc.layernorm(h)
    return torch.zeros(b, n, d, dtype=h.dtype, device=h.device).scatter(1, pos.unsqueeze(-1).expand(-1, -1, d), h)


def jepa_loss(model, target, x: torch.Tensor, ctx: torch.Tensor, tgt: torch.Tensor) -> torch.Tensor:
    b = x.shape[0]
    cm = [ctx.unsqueeze(0).expand(b, -1).to(x.device)]
    tm = [tgt.unsqueeze(0).expand(b, -1).to(x.device)]
    states = context_encode(model, x, ctx)
    pred = model.predictor(encoder_hidden_states=states, context_mask=cm, target_mask=tm).last_hidden_state
    with torch.no_grad():
        full = target.encoder(pixel_values_videos=x).last_hidden_state
        y = F.layer_norm(full, full.shape[-1:])
        y = torch.gather(y, 1, tm[0].unsqueeze(-1).expand(-1, -1, y.shape[-1]))
    return F.l1_loss(pred, y)


def pretrain_teacher(cfg, data_dirs, out, settings: PretrainSettings | None = None, *,
                     weight_decay: float = 0.04, log=print, progress: bool = False) -> dict:
    """Pretrain and save the teacher; `progress` draws a tqdm bar (the log lines are written above it)."""
    from tqdm import tqdm
    from transformers import VJEPA2Model

    from futureduet.models.teacher import tiny_vjepa2_config

    settings = settings or PretrainSettings()
    steps, batch_size, lr, ema = settings.steps, settings.batch_size, settings.lr, settings.ema
    mask_ratio, seed, max_episodes = settings.mask_ratio, settings.seed, settings.max_episodes
    tcfg = cfg.wrist.teacher
    torch.manual_seed(seed)
    gen = torch.Generator().manual_seed(seed)
    clips = WristClips(cfg, data_dirs, max_episodes)
    model = VJEPA2Model(tiny_vjepa2_config(tcfg)).train()
    target = copy.deepcopy(model).eval().requires_grad_(False)
    opt = torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay, betas=(0.9, 0.95))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda s: min(1.0, (s + 1) / max(1, steps // 10)) * 0.5 * (1 + math.cos(math.pi * min(s, steps) / steps)))
    g = tcfg.crop_size // tcfg.patch_size
    grid = (tcfg.frames_per_clip // tcfg.tubelet_size, g, g)
    held_gen = torch.Generator().manual_seed(seed + 12345)
    held = clips.sample(batch_size, held_gen)
    held_masks = [tube_mask(grid, mask_ratio, held_gen) for _ in range(2)]

    def held_loss(m, tgt_model) -> float:
        m.eval()
        with torch.no_grad():
            v = float(np.mean([jepa_loss(m, tgt_model, held, c, t).item() for c, t in held_masks]))
        m.train()
        return v

    before = held_loss(model, target)
    history, t0 = [], time.perf_counter()
    bar = tqdm(total=steps, desc="teacher", dynamic_ncols=True, disable=not progress)
    for step in range(steps):
        ctx, tgt = tube_mask(grid, mask_ratio, gen)
        loss = jepa_loss(model, target, clips.sample(batch_size, gen), ctx, tgt)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()
        sched.step()
        with torch.no_grad():  # EMA of the context encoder into the target encoder (predictor unused)
            for p_t, p in zip(target.parameters(), model.parameters()):
                p_t.mul_(ema).add_(p.detach(), alpha=1 - ema)
        history.append(loss.item())
        bar.update(1)
        bar.set_postfix(loss=f"{history[-1]:.4f}", refresh=False)
        if log and (step % max(1, steps // 10) == 0 or step == steps - 1):
            line = f"step {step:5d}  loss {history[-1]:.4f}  lr {sched.get_last_lr()[0]:.2e}"
            # print() under a live bar would leave a torn bar line behind it in the terminal
            (tqdm.write if log is print and not bar.disable else log)(line)
    bar.close()
    # Held-out JEPA loss of the final EMA encoder as its own target, vs the same at initialisation.
    after = held_loss(model, target)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    target.save_pretrained(str(out))
    info = {"kind": tcfg.kind, "objective": "JEPA masked-token prediction, EMA target encoder, L1, tube masking",
                "steps": steps, "batch_size": batch_size, "lr": lr, "ema": ema, "mask_ratio": mask_ratio, "seed": seed,
                "train_loss_first": history[0], "train_loss_last": float(np.mean(history[-max(1, min(10, steps // 4)):])),
                "heldout_loss_init": before, "heldout_loss_final": after, "seconds": round(time.perf_counter() - t0, 1),
                "data": clips.sources, "teacher_config": {k: getattr(tcfg, k) for k in ("hidden_size", "frames_per_clip",
                                                                                   "tubelet_size", "crop_size", "patch_size",
                                                                                   "num_hidden_layers", "num_attention_heads")}}
    (out / "futureduet_teacher.json").write_text(json.dumps(info, indent=1))
    return info
