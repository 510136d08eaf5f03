"""Mixture-of-transformers joint attention between the VideoDiT and ActionDiT experts.

Each expert keeps its own modulation, norms, Q/K/V projections, QK-RMSNorm and RoPE; their Q/K/V
are concatenated into ONE attention call with a boolean mask, and the outputs are split back to
each expert's own output projection, gate, cross-attention and FFN (Fast-WAM's layout). Both
experts' blocks expose the attribute names of diffusers' `WanTransformerBlock` (norm1, attn1,
norm2, attn2, norm3, ffn, scale_shift_table), so the functions below serve both.

Legend: B batch, L tokens, Hh heads, Dh head dim, D expert width.
Masks (True = may attend), token groups: C context video frame(s), F future video frames, A actions.
    C -> C;   F -> C, F;   A -> C, A.   Video never sees actions; actions never see future video.
"""

from __future__ import annotations

import functools

import torch
import torch.nn.functional as F


def apply_rotary(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Wan's interleaved rotary embedding; x (B, L, Hh, Dh), cos/sin (1, L, 1, Dh).

    The even and odd outputs are stacked into place (one op) instead of written through two strided
    copies into an empty tensor: the same products and sums, so the same bits (tests/models)."""
    x1, x2 = x.unflatten(-1, (-1, 2)).unbind(-1)
    c = cos[..., 0::2]
    s = sin[..., 1::2]
    return torch.stack((x1 * c - x2 * s, x1 * s + x2 * c), dim=-1).flatten(-2).type_as(x)


def modulation(block, timestep_proj: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """Six adaLN terms (shift, scale, gate, c_shift, c_scale, c_gate), each (B, L or 1, D).

    timestep_proj is (B, L, 6, D) for per-token timesteps or (B, 6, D) for one per sample."""
    if timestep_proj.ndim == 3:
        timestep_proj = timestep_proj.unsqueeze(1)
    mods = (block.scale_shift_table.unsqueeze(0) + timestep_proj.float()).chunk(6, dim=2)
    return tuple(m.squeeze(2) for m in mods)


def expert_qkv(block, x: torch.Tensor, mods, rope: tuple[torch.Tensor, torch.Tensor]):
    """Self-attention inputs of one expert: q, k, v each (B, Hh, L, Dh), RoPE applied to q and k."""
    shift, scale = mods[0], mods[1]
    h = (block.norm1(x.float()) * (1 + scale) + shift).type_as(x)
    attn = block.attn1
    q = attn.norm_q(attn.to_q(h)).unflatten(2, (attn.heads, -1))
    k = attn.norm_k(attn.to_k(h)).unflatten(2, (attn.heads, -1))
    v = attn.to_v(h).unflatten(2, (attn.heads, -1))
    q = apply_rotary(q, *rope)
    k = apply_rotary(k, *rope)
    return q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2)


def cross_kv(block, context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Cross-attention K/V of a (B, Lc, D) context, (B, Hh, Lc, Dh) each; cacheable across steps."""
    attn = block.attn2
    k = attn.norm_k(attn.to_k(context)).unflatten(2, (attn.heads, -1)).transpose(1, 2)
    v = attn.to_v(context).unflatten(2, (attn.heads, -1)).transpose(1, 2)
    return k, v


def expert_finish(block, x: torch.Tensor, attn_out: torch.Tensor, mods, ctx_kv) -> torch.Tensor:
    """Everything after the joint attention: out-projection + gate, cross-attention, gated FFN.

    attn_out (B, Hh, L, Dh) is this expert's slice of the joint attention output."""
    gate, c_shift, c_scale, c_gate = mods[2], mods[3], mods[4], mods[5]
    a = block.attn1
    o = a.to_out[1](a.to_out[0](attn_out.transpose(1, 2).flatten(2).type_as(x)))
    x = (x.float() + o * gate).type_as(x)
    # Cross-attention to the text/proprio (and, for actions, Duet) tokens.
    c = block.attn2
    h = block.norm2(x.float()).type_as(x)
    q = c.norm_q(c.to_q(h)).unflatten(2, (c.heads, -1)).transpose(1, 2)
    o = F.scaled_dot_product_attention(q, ctx_kv[0], ctx_kv[1])
    x = x + c.to_out[1](c.to_out[0](o.transpose(1, 2).flatten(2).type_as(x)))
    h = (block.norm3(x.float()) * (1 + c_scale) + c_shift).type_as(x)
    return (x.float() + block.ffn(h).float() * c_gate).type_as(x)


def joint_attention(
    q: torch.Tensor, k: torch.Tensor, v: torch.Tensor, mask: torch.Tensor | None, return_probs_rows: slice | None = None
):
    """One attention call over the concatenated experts. mask (Lq, Lk) bool, True = attend.

    With `return_probs_rows`, the attention probabilities of those query rows are also returned
    (B, Hh, rows, Lk), computed explicitly; used by the attention-readout diagnostic only."""
    out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
    if return_probs_rows is None:
        return out, None
    qs = q[:, :, return_probs_rows].float()
    logits = qs @ k.float().transpose(-1, -2) / q.shape[-1] ** 0.5
    if mask is not None:
        logits = logits.masked_fill(~mask[return_probs_rows], float("-inf"))
    return out, logits.softmax(-1)


def joint_mask(n_ctx: int, n_fut: int, n_act: int, device=None) -> torch.Tensor:
    """Mask for queries [F; A] over keys [C; F; A] (the context tokens were run first: they attend
    only to themselves, so their K/V do not depend on F or A; see FutureDuet._prefill).

    Built once per (sizes, device) and shared (every joint block of every step asks for the same
    one): callers must not write into it."""
    return _joint_mask(int(n_ctx), int(n_fut), int(n_act), torch.device(device) if device is not None else None)


@functools.lru_cache(maxsize=64)
def _joint_mask(n_ctx: int, n_fut: int, n_act: int, device) -> torch.Tensor:
    lq, lk = n_fut + n_act, n_ctx + n_fut + n_act
    m = torch.zeros(lq, lk, dtype=torch.bool, device=device)
    m[:n_fut, : n_ctx + n_fut] = True  # future video: context + future video
    m[n_fut:, :n_ctx] = True  # actions: context video
    m[n_fut:, n_ctx + n_fut :] = True  # actions: actions
    return m


def full_joint_mask(n_ctx: int, n_fut: int, n_act: int, device=None) -> torch.Tensor:
    """The single-pass mask over [C; F; A] x [C; F; A] (reference for the two-phase pass above)."""
    n = n_ctx + n_fut + n_act
    m = torch.zeros(n, n, dtype=torch.bool, device=device)
    m[:n_ctx, :n_ctx] = True
    m[n_ctx:] = joint_mask(n_ctx, n_fut, n_act, device)
    return m
