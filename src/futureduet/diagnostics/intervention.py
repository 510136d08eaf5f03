"""K/V intervention: do the features of a region change the action?

For one query, the action chunk is sampled with fixed noise (a0), then again with the K/V of
region X's context tokens replaced by the mean main-view K/V (`FutureDuet.intervene_kv`) in the
chosen blocks (aX). The raw effect d(X) = RMS(aX - a0) over the chunk (normalised action space).
To compare regions of different size, it is divided by the mean effect of `draws` size-matched
random background sets (same count of tokens, same noise):

    R(X) = d(X) / mean_k d(B_k),   |B_k| = |X|, B_k drawn from the background tokens.

R = 1: the region matters as much as any background patch of its size; > 1: more. The paper
names R(O)/R(G) without a formula; this normalisation is our choice (docs/diagnostics.md).
"""

from __future__ import annotations

import numpy as np
import torch

from futureduet.diagnostics.regions import QueryRegions


def _rms(a: torch.Tensor, b: torch.Tensor) -> float:
    return float((a.float() - b.float()).pow(2).mean().sqrt())


@torch.no_grad()
def kv_sensitivity(model, inputs: dict, noise: torch.Tensor, regions: QueryRegions, *, draws: int,
                   rng: np.random.Generator, layers: tuple[int, ...] | None, num_steps: int | None,
                   baseline: torch.Tensor | None = None) -> dict[str, float]:
    """R(O), R(G) and the raw effects d(O), d(G), d(B) of one query; NaN where a region is empty
    or the background has fewer tokens than the region."""
    a0 = baseline if baseline is not None else model.sample_actions(inputs, num_steps=num_steps, noise=noise)

    def effect(idx: torch.Tensor) -> float:
        with model.intervene_kv(idx, layers=layers):
            return _rms(model.sample_actions(inputs, num_steps=num_steps, noise=noise), a0)

    out: dict[str, float] = {}
    bg = regions.background.numpy()
    for name, idx in (("O", regions.object), ("G", regions.robot)):
        n = idx.numel()
        if n == 0 or bg.size < n:
            out[f"R_{name}"] = out[f"d_{name}"] = out[f"d_B{name}"] = float("nan")
            continue
        d = effect(idx)
        ref = [effect(torch.as_tensor(rng.choice(bg, size=n, replace=False))) for _ in range(draws)]
        ref_mean = float(np.mean(ref))
        out[f"d_{name}"], out[f"d_B{name}"] = d, ref_mean
        out[f"R_{name}"] = d / ref_mean if ref_mean > 0 else float("nan")
    return out
