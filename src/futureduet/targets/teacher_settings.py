"""The embedded teacher's pretraining hyperparameters, written once (no torch import: the CLI and
the pipeline read them without loading the model code)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PretrainSettings:
    """Teacher pretraining hyperparameters. The one place they are written: `futureduet teacher
    pretrain`'s arguments and the pipeline's `TeacherConfig` both extend this class."""

    steps: int = 300
    batch_size: int = 8
    lr: float = 1e-3
    ema: float = 0.99  # target encoder = EMA of the context encoder
    mask_ratio: float = 0.5  # share of the token grid hidden by the tube mask
    seed: int = 0
    max_episodes: int | None = None  # per dataset
