"""Loss terms: flow matching (video, actions), focal-Tversky (masks), focal-Dice (skeletons),
masked L1 (wrist future latents / RGB). Each returns a scalar; masks select valid entries only."""

from __future__ import annotations

import torch


def _masked_mean(values: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    mask = mask.to(values.dtype)
    return (values * mask).sum() / mask.sum().clamp_min(1.0)


def flow_video_loss(pred, target, weight, frame_mask, spatial_mask=None) -> torch.Tensor:
    """pred/target (B, C, K, h, w) over future frames only; weight (B,); frame_mask (B, K);
    spatial_mask (h, w) optionally restricts the loss to part of the latent image."""
    err = (pred.float() - target.float()).pow(2).mean(dim=1)  # (B, K, h, w)
    if spatial_mask is None:
        per_frame = err.mean(dim=(2, 3))
    else:
        m = spatial_mask.to(err.dtype)
        per_frame = (err * m).sum(dim=(2, 3)) / m.sum().clamp_min(1.0)
    return _masked_mean(per_frame * weight[:, None], frame_mask)


def flow_action_loss(pred, target, weight, action_mask) -> torch.Tensor:
    """pred/target (B, H, A); weight (B,); action_mask (B, H)."""
    per_step = (pred.float() - target.float()).pow(2).mean(-1)  # (B, H)
    return _masked_mean(per_step * weight[:, None], action_mask)


# (1 - index)^gamma with gamma < 1 has an infinite derivative at 0 (a perfectly predicted map):
# the base is clamped at a small epsilon, so a perfect map gets a zero gradient instead of NaN.
_FOCAL_EPS = 1e-6


def _focal(one_minus_index: torch.Tensor, gamma: float) -> torch.Tensor:
    return one_minus_index.clamp_min(_FOCAL_EPS).pow(gamma)


def focal_tversky_loss(logits, target, valid, alpha: float, beta: float, gamma: float, smooth: float = 1.0):
    """(1 - TI)^gamma with TI = TP / (TP + alpha FN + beta FP), per map; logits/target (..., H, W),
    valid (...) selects the maps that count (e.g. a task without a target region)."""
    p = torch.sigmoid(logits.float())
    g = target.float()
    tp = (p * g).sum((-2, -1))
    fn = ((1 - p) * g).sum((-2, -1))
    fp = (p * (1 - g)).sum((-2, -1))
    ti = (tp + smooth) / (tp + alpha * fn + beta * fp + smooth)
    return _masked_mean(_focal(1 - ti, gamma), valid)


def focal_dice_loss(logits, target, valid, gamma: float, smooth: float = 1.0):
    """(1 - Dice)^gamma per map on soft skeleton targets in [0, 1]."""
    p = torch.sigmoid(logits.float())
    g = target.float()
    inter = (p * g).sum((-2, -1))
    dice = (2 * inter + smooth) / (p.sum((-2, -1)) + g.sum((-2, -1)) + smooth)
    return _masked_mean(_focal(1 - dice, gamma), valid)


def masked_l1_loss(pred, target, element_mask) -> torch.Tensor:
    """|Omega|^-1 sum_{i in Omega} |pred_i - target_i| over valid elements (mask broadcasts)."""
    mask = element_mask.to(pred.dtype)
    while mask.ndim < pred.ndim:
        mask = mask.unsqueeze(-1)
    mask = mask.expand_as(pred)
    return ((pred.float() - target.float()).abs() * mask).sum() / mask.sum().clamp_min(1.0)
