"""The training recipe each model size was tuned with, in one place (`train`, `demo`, `study run`).

Paper-sized models keep Fast-WAM's recipe: `TrainConfig`'s own defaults (AdamW (0.9, 0.95),
lr 1e-4, cosine after 5% warm-up, no EMA). Tiny-sized models (the embedded `tiny*` and
`fastwam-tiny*` presets) train with the recipe the CPU sweep chose (docs/recipe.md): at lr 1e-4
their action loss plateaued within 100 steps (mean 0.72 at step 100, 0.80 at 600) and the policy
learned little more than each task's mean action; lr 3e-4 with an EMA of the weights and 2,000
steps took mw-quick from 0.40 to 0.60 (17 episodes per task).
"""

from __future__ import annotations

TINY_RECIPE = {"lr": 3e-4, "ema_decay": 0.999, "steps": 2000}


def is_tiny(model) -> bool:
    """A CPU-sized model (the same test as the one-thread default of `train`)."""
    return model.video.inner_dim <= 256


def recipe_for(model) -> dict:
    """TrainConfig fields that differ from its defaults for this model ({} for paper sizes)."""
    return dict(TINY_RECIPE) if is_tiny(model) else {}
