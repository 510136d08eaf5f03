"""`TrainConfig`: everything `futureduet train` needs besides the data, as one frozen dataclass.

The model config is a field (`model`), so tyro exposes every FutureDuet field as an override,
e.g. `--model.video.num-layers 2` or `--model.loss.lambda-wrist 0.5`. The preset itself is chosen
by `--config NAME|config.json` before tyro parses the rest (tyro needs a concrete default to print
the preset's values in `--help`).

Optimiser and schedule follow Fast-WAM's recipe (docs/training.md): AdamW (0.9, 0.95), lr 1e-4,
weight decay 0.01, cosine decay after a 5 % linear warm-up, gradient clipping at 1.0.
"""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from futureduet.configs import ConfigError, FutureDuetConfig

MixedPrecision = Literal["auto", "no", "bf16", "fp16"]


@dataclass(frozen=True)
class TrainConfig:
    model: FutureDuetConfig
    # ---- where ----
    out: str = "runs/train"  # RUN directory: checkpoints/, metrics.jsonl, tb/
    data: str | None = None  # LeRobot dataset; None trains on `cfg.fake_batch` (smoke tests, benches)
    cache: str | None = None  # target cache built by `futureduet cache` for (model config, data)
    norm_stats: str | None = None  # default DATA/meta/norm_stats.json (`futureduet data stats`)
    fake_pool: int = 0  # fake batches only: cycle this many distinct batches (1 = overfit one); 0 = new each step
    # Random shift + brightness/contrast jitter of the online wrist encoder's input frames
    # (data/transforms.py WristAugment; cached targets untouched). Off: Fast-WAM augments nothing.
    augment_wrist: bool = False
    # Random shift (up to 4 px) of the main view, applied to its cached pixel-codec latents and to
    # the mask / skeleton targets alike (data/transforms.py MainViewShift; pixel codec only).
    augment_main: bool = False
    # ---- how long ----
    steps: int = 1000  # optimiser steps; the schedule is laid out over this many
    stop_at: int | None = None  # end this invocation early at this step (then --resume), schedule unchanged
    batch_size: int = 8  # per process
    grad_accum: int = 1
    # ---- optimiser / schedule (Fast-WAM) ----
    optimizer: Literal["adamw", "adamw8bit"] = "adamw"  # adamw8bit: bitsandbytes, CUDA only (memory)
    lr: float = 1e-4
    betas: tuple[float, float] = (0.9, 0.95)
    weight_decay: float = 0.01
    warmup_frac: float = 0.05
    min_lr_frac: float = 0.0  # cosine floor as a fraction of lr
    grad_clip: float = 1.0
    ema_decay: float | None = None  # e.g. 0.999: keep an EMA of the weights; the export uses it
    # ---- memory / speed ----
    mixed_precision: MixedPrecision = "auto"  # auto: bf16 on a CUDA device that supports it, else fp32
    gradient_checkpointing: bool = False
    threads: int | None = None  # torch intra-op threads on CPU (None: 1 for tiny models, see cli.py)
    num_workers: int = 2
    # DDP: tolerate trainable parameters that get no gradient in a step. Off: every trainable
    # parameter of every preset and study arm gets a gradient from compute_loss
    # (tests/models/test_gradients.py checks it), and the unused-parameter search costs a graph walk per step.
    ddp_find_unused: bool = False
    # ---- checkpoints ----
    save_every: int = 500
    keep_last: int = 3
    resume: bool = False  # continue from the newest complete checkpoint in OUT/checkpoints
    export_deployed: bool = True  # OUT/deployed: pruned model for `serve` / `eval sim`
    # ---- observability ----
    log_every: int = 1
    progress: bool = True
    tensorboard: bool = True
    wandb: bool = False  # needs `pip install wandb`; project below
    wandb_project: str = "futureduet"
    eval_every: int = 0  # 0: never; else run `eval sim` on the exported model every N steps
    eval_suite: str = "mw-quick"
    eval_episodes: int = 2
    eval_tasks: tuple[str, ...] = ()  # a subset of the suite's tasks (default: all)
    eval_workers: int = 1
    # ---- faults ----
    max_bad_steps: int = 3  # consecutive non-finite steps before the run stops
    seed: int = 0

    # ------------------------------------------------------------------ checks
    def validate(self) -> TrainConfig:
        errs = []
        if self.steps < 1:
            errs.append(f"steps must be >= 1 (got {self.steps})")
        if self.stop_at is not None and not 0 < self.stop_at <= self.steps:
            errs.append(f"stop_at must be in 1..steps ({self.steps}), got {self.stop_at}")
        if self.batch_size < 1 or self.grad_accum < 1:
            errs.append("batch_size and grad_accum must be >= 1")
        if not 0 <= self.warmup_frac < 1:
            errs.append(f"warmup_frac must be in [0, 1), got {self.warmup_frac}")
        if self.ema_decay is not None and not 0 < self.ema_decay < 1:
            errs.append(f"ema_decay must be in (0, 1), got {self.ema_decay}")
        if self.save_every < 1 or self.keep_last < 1:
            errs.append("save_every and keep_last must be >= 1")
        if self.max_bad_steps < 1:
            errs.append("max_bad_steps must be >= 1")
        if self.eval_every < 0:
            errs.append(f"eval_every must be >= 0 (0: no periodic evaluation), got {self.eval_every}")
        if self.eval_every and (self.eval_episodes < 1 or self.eval_workers < 1):
            errs.append(f"eval_episodes and eval_workers must be >= 1 (got {self.eval_episodes}, {self.eval_workers})")
        h, w = self.model.main_image_size
        if self.eval_every and h != w:
            # The embedded suites render square cameras; `eval sim --image-size` can still score it.
            errs.append(f"--eval-every needs a square main image (the embedded suites render square cameras), "
                        f"this model's is {h}x{w}: train with --eval-every 0 and score it with "
                        "`futureduet eval sim --image-size N`")
        if (self.data is None) != (self.cache is None):
            errs.append("--data and --cache go together (leave both out to train on fake batches)")
        if self.data is not None and not Path(self.data).is_dir():
            errs.append(f"--data {self.data}: not a directory")
        if Path(self.out).exists() and not Path(self.out).is_dir():
            errs.append(f"--out {self.out}: exists and is not a directory (the run directory)")
        if self.cache is not None and not Path(self.cache).is_dir():
            errs.append(f"--cache {self.cache}: not a directory (build it with `futureduet cache`)")
        if errs:
            raise ConfigError("invalid training config:\n  - " + "\n  - ".join(errs))
        self.model.validate()
        return self

    @property
    def final_step(self) -> int:
        return self.stop_at if self.stop_at is not None else self.steps

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        data = dict(data)
        model = FutureDuetConfig.from_dict(data.pop("model"))
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ConfigError(f"train_config.json: unknown fields {unknown}")
        # JSON has no tuples: give tuple fields their type back (a list default also makes tyro warn).
        for f in dataclasses.fields(cls):
            if str(f.type).startswith("tuple") and isinstance(data.get(f.name), list):
                data[f.name] = tuple(data[f.name])
        return cls(model=model, **data)

    def save(self, path: Path) -> None:
        path.write_text(json.dumps(self.to_dict(), indent=2))


# Fields that may change between a run and its resumption without changing what is computed.
# `out` is where the run lives, not a setting: a copied or moved run directory resumes.
RESUMABLE_CHANGES = frozenset({
    "out", "stop_at", "resume", "progress", "tensorboard", "wandb", "wandb_project", "eval_every", "eval_episodes",
    "eval_workers", "eval_suite", "eval_tasks", "num_workers", "threads", "save_every", "keep_last", "log_every",
    "export_deployed", "max_bad_steps",
})


def resume_mismatches(saved: TrainConfig, now: TrainConfig) -> list[str]:
    """Field paths where `now` differs from the run being resumed (other than harmless ones)."""
    a, b = saved.to_dict(), now.to_dict()
    out: list[str] = []

    def walk(x, y, prefix):
        if isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                walk(x.get(k), y.get(k), f"{prefix}{k}.")
        elif _norm(x) != _norm(y):
            out.append(f"{prefix[:-1]}: {x!r} -> {y!r}")

    for k in sorted(set(a) | set(b)):
        if k not in RESUMABLE_CHANGES:
            walk(a.get(k), b.get(k), f"{k}.")
    return out


def _norm(v):
    return [_norm(x) for x in v] if isinstance(v, (list, tuple)) else v
