"""Attention readout: where ActionDiT's action queries read in the main view.

From `FutureDuet.capture_attention` (action-query -> context attention of the chosen joint
blocks, at every Euler step) one map per query is formed: the mean over Euler steps, blocks,
heads and action tokens, restricted to the main view's tokens and renormalised to sum to 1.

* RR(X) = mean attention on a region-X token / mean attention on a background token. The paper
  compares with "a size-matched background"; the mean over the whole background is the expected
  value of a size-matched random draw, so it is used directly (no sampling noise).
  RR = 1: the region gets what its size predicts; > 1: it is read preferentially.
* OCE (object-centre error) = distance between the attention-weighted centroid of the main view
  and the object's centroid (coverage-weighted token centres), divided by the token grid's
  diagonal: 0 = aligned, lower is better. The paper gives no formula; this is our definition.
"""

from __future__ import annotations

import numpy as np
import torch

from futureduet.diagnostics.regions import QueryRegions, TokenGrid


def main_view_attention(probs: torch.Tensor, grid: TokenGrid) -> np.ndarray:
    """probs (steps, layers, B=1, heads, H, Lc) from `AttentionProbe.stacked()` -> (num_main,)
    distribution over the main-view tokens (row-major)."""
    if probs.ndim != 6 or probs.shape[2] != 1:
        raise ValueError(f"expected attention of one query (steps, layers, 1, heads, H, Lc), got {tuple(probs.shape)}")
    a = probs.float().mean(dim=(0, 1, 2, 3, 4))  # (Lc,)
    main = a[grid.main_index()]
    total = float(main.sum())
    if total <= 0:
        raise ValueError("the action queries put no attention on the main view")
    return (main / total).numpy()


def readout_metrics(attn_main: np.ndarray, regions: QueryRegions, grid: TokenGrid) -> dict[str, float]:
    """RR(O), RR(G), OCE of one query; NaN where a region is empty (e.g. object out of view)."""
    pos = lambda idx: grid.main_position(idx).numpy()
    bg = attn_main[pos(regions.background)]
    bg_mean = float(bg.mean()) if bg.size else float("nan")

    def ratio(idx: torch.Tensor) -> float:
        if idx.numel() == 0 or not np.isfinite(bg_mean) or bg_mean <= 0:
            return float("nan")
        return float(attn_main[pos(idx)].mean() / bg_mean)

    centres = grid.centres()
    w = regions.object_coverage.reshape(-1)
    if w.sum() > 0:
        obj_c = (centres * w[:, None]).sum(0) / w.sum()
        att_c = (centres * attn_main[:, None]).sum(0)
        oce = float(np.linalg.norm(att_c - obj_c) / grid.diagonal)
    else:
        oce = float("nan")
    return {"RR_O": ratio(regions.object), "RR_G": ratio(regions.robot), "OCE": oce}
