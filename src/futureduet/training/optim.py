"""Optimiser and learning-rate schedule: Fast-WAM's recipe (docs/training.md).

AdamW (0.9, 0.95), lr 1e-4, weight decay 0.01 on every trainable parameter (the base applies one
plain AdamW to all of them; we do not special-case norms and biases), cosine decay to
`min_lr_frac * lr` after a linear warm-up over the first `warmup_frac` of the steps.
Only parameters with requires_grad enter the optimiser, so the frozen codec / teacher carry no
optimiser state (2 x their size in fp32 for Adam's moments).
"""

from __future__ import annotations

import math

import torch


def trainable_parameters(model) -> list[torch.nn.Parameter]:
    return [p for p in model.parameters() if p.requires_grad]


def build_optimizer(model, cfg) -> torch.optim.Optimizer:
    params = trainable_parameters(model)
    if not params:
        raise ValueError("the model has no trainable parameters")
    kw = {"lr": cfg.lr, "betas": tuple(cfg.betas), "weight_decay": cfg.weight_decay}
    if getattr(cfg, "optimizer", "adamw") == "adamw8bit":
        # bitsandbytes' 8-bit AdamW keeps both moments in 8 bits (2 bytes/param instead of 8): for the
        # ~6B paper presets that is ~12 GB instead of ~48 GB, what lets training fit one 80 GB GPU.
        try:
            import bitsandbytes as bnb
        except ImportError:
            raise ValueError("--optimizer adamw8bit needs bitsandbytes (`pip install bitsandbytes`, CUDA only)") from None
        return bnb.optim.AdamW8bit(params, **kw)
    # Without CUDA, the fused CPU kernel: on tiny it takes the step from 32 to 7 ms (one kernel per
    # parameter instead of a dozen; measured 2026-12-16, f900798). The CUDA path keeps torch's default.
    if not torch.cuda.is_available() and all(p.device.type == "cpu" for p in params):
        kw["fused"] = True
    return torch.optim.AdamW(params, **kw)


class WarmupCosine:
    """lr multiplier at scheduler position `s` (0-based: s optimiser steps taken so far).
    A plain object (not a closure) so LambdaLR's state_dict stays JSON-friendly."""

    def __init__(self, total: int, warmup_frac: float, min_frac: float = 0.0):
        self.total = int(total)
        self.warmup = max(round(warmup_frac * total), 0)
        self.min_frac = float(min_frac)

    def __call__(self, s: int) -> float:
        if self.warmup and s < self.warmup:
            return (s + 1) / self.warmup  # step 0 already trains at lr/warmup, never at 0
        span = max(self.total - self.warmup, 1)
        prog = min(max(s - self.warmup, 0) / span, 1.0)
        return self.min_frac + (1 - self.min_frac) * 0.5 * (1 + math.cos(math.pi * prog))


def build_scheduler(optimizer, cfg) -> torch.optim.lr_scheduler.LambdaLR:
    return torch.optim.lr_scheduler.LambdaLR(optimizer, WarmupCosine(cfg.steps, cfg.warmup_frac, cfg.min_lr_frac))
