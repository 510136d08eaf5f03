"""VideoDiT: the Wan2.2 video expert, built from diffusers' `WanTransformer3DModel`.

The expert's parameters ARE a `WanTransformer3DModel` (attribute `wan`), so a local copy of
Wan-AI/Wan2.2-TI2V-5B-Diffusers (its `transformer/` folder) loads with no missing or unexpected
keys. FutureDuet does not call `wan.forward` (which attends over all video tokens): it runs the
blocks itself through `models/mot.py` to share attention with the action expert, reusing the
Wan submodules for patch embedding, RoPE, time/text conditioning and the output head.

Legend: B batch, C latent channels, F latent frames, h/w latent size, L tokens, D = 3072 (paper).
"""

from __future__ import annotations

import torch
from diffusers import WanTransformer3DModel
from torch import nn

from futureduet.configs.schema import VideoDiTConfig
from futureduet.models.scene_keypoints import token_coordinates


class VideoDiT(nn.Module):
    def __init__(self, cfg: VideoDiTConfig):
        super().__init__()
        self.cfg = cfg
        if cfg.pretrained_path:
            self.wan, info = WanTransformer3DModel.from_pretrained(cfg.pretrained_path, output_loading_info=True)
            self.loading_info = info
            _check_wan_config(self.wan, cfg)
        else:
            self.wan = WanTransformer3DModel(**cfg.wan_kwargs())
            self.loading_info = None
        # Outside `wan`, so a Wan checkpoint still loads with no unexpected or missing keys.
        self.position = SpatialPositionFeatures(cfg.inner_dim) if cfg.position_features else None
        self._rope_cache: dict[tuple, tuple[torch.Tensor, torch.Tensor]] = {}

    # ------------------------------------------------------------------ pieces used by FutureDuet
    @property
    def blocks(self) -> nn.ModuleList:
        return self.wan.blocks

    @property
    def num_layers(self) -> int:
        return len(self.wan.blocks)

    def patchify(self, latents: torch.Tensor) -> torch.Tensor:
        """(B, C, F, h, w) -> tokens (B, F*h'*w', D), frame-major as in Wan."""
        x = self.wan.patch_embedding(latents.to(self.wan.patch_embedding.weight.dtype))
        if self.position is not None:
            x = x + self.position(x.shape[-2:], x.device, x.dtype)[:, None]  # (D, 1, h, w): every frame alike
        return x.flatten(2).transpose(1, 2).contiguous()

    def rope(self, latent_shape: tuple[int, ...], device) -> tuple[torch.Tensor, torch.Tensor]:
        """RoPE (cos, sin), each (1, L, 1, Dh), for a latent video of shape (B, C, F, h, w)."""
        # Wan's RoPE reads only the shape of its input (a meta tensor allocates nothing) and its
        # fixed frequency buffers: the tables are built once per (frames, h, w, device, buffers) and
        # reused by every later call (a training step asked for them twice, a sampling call once).
        r = self.wan.rope
        if torch.compiler.is_compiling():  # traced once into the graph: nothing to cache
            cos, sin = r(torch.empty(latent_shape, device="meta"))
            return cos.to(device), sin.to(device)
        key = (tuple(latent_shape[2:]), str(device), r.freqs_cos.dtype, r.freqs_cos.device, r.freqs_cos.data_ptr())
        hit = self._rope_cache.get(key)
        if hit is None:
            cos, sin = r(torch.empty(latent_shape, device="meta"))
            hit = (cos.to(device), sin.to(device))
            if len(self._rope_cache) >= 16:
                self._rope_cache.clear()
            self._rope_cache[key] = hit
        return hit

    def time(self, timesteps: torch.Tensor, dtype: torch.dtype):
        """Per-token timesteps (B, L) (L may be 1 to broadcast over tokens) ->
        temb (B, L, D) and the adaLN projection (B, L, 6, D); the same maths as Wan's embedder."""
        ce = self.wan.condition_embedder
        b, n = timesteps.shape
        t = ce.timesteps_proj(timesteps.flatten()).unflatten(0, (b, n))
        t = t.to(next(ce.time_embedder.parameters()).dtype)
        temb = ce.time_embedder(t).to(dtype)
        return temb, ce.time_proj(ce.act_fn(temb)).unflatten(2, (6, -1))

    def text(self, context: torch.Tensor) -> torch.Tensor:
        """Text/proprio context (B, Lt, text_dim) -> (B, Lt, D)."""
        return self.wan.condition_embedder.text_embedder(context)

    def head(self, x: torch.Tensor, temb: torch.Tensor, frames: int, hw: tuple[int, int]) -> torch.Tensor:
        """Output norm + projection + unpatchify: tokens (B, L, D) -> velocity (B, C, F, h, w)."""
        shift, scale = (self.wan.scale_shift_table.unsqueeze(0) + temb.unsqueeze(2)).chunk(2, dim=2)
        x = (self.wan.norm_out(x.float()) * (1 + scale.squeeze(2)) + shift.squeeze(2)).type_as(x)
        x = self.wan.proj_out(x)
        pt, ph, pw = self.cfg.patch_size
        b = x.shape[0]
        hh, ww = hw[0] // ph, hw[1] // pw
        x = x.reshape(b, frames // pt, hh, ww, pt, ph, pw, -1)
        x = x.permute(0, 7, 1, 4, 2, 5, 3, 6)
        return x.flatten(6, 7).flatten(4, 5).flatten(2, 3)


class SpatialPositionFeatures(nn.Module):
    """(h, w) token grid -> (D, h, w): sin/cos of each token's row and column, both normalised to
    [-1, 1] (so the signal means the same place at any grid size), at `num_freqs` octaves, mapped
    to the model width by a linear layer that starts at zero."""

    def __init__(self, dim: int, num_freqs: int = 8):
        super().__init__()
        self.register_buffer("freqs", torch.pi * 2.0 ** torch.arange(num_freqs).float() / 2, persistent=False)
        self.proj = nn.Linear(4 * num_freqs, dim)
        nn.init.zeros_(self.proj.weight)
        nn.init.zeros_(self.proj.bias)

    def forward(self, hw: tuple[int, int], device, dtype) -> torch.Tensor:
        h, w = int(hw[0]), int(hw[1])
        grid = token_coordinates((h, w)).to(device).view(h, w, 2)
        ang = grid[..., None] * self.freqs.to(device)  # (h, w, 2, F)
        feats = torch.cat([ang.sin(), ang.cos()], dim=-1).flatten(2)  # (h, w, 4F)
        return self.proj(feats.to(self.proj.weight.dtype)).permute(2, 0, 1).to(dtype)


def _check_wan_config(wan: WanTransformer3DModel, cfg: VideoDiTConfig) -> None:
    want = cfg.wan_kwargs()
    got = {k: wan.config[k] for k in want}
    got["patch_size"] = tuple(got["patch_size"])
    diffs = {k: (got[k], want[k]) for k in want if got[k] != want[k] and k not in ("rope_max_seq_len",)}
    if diffs:
        lines = ", ".join(f"{k}: checkpoint {g!r} vs config {w!r}" for k, (g, w) in diffs.items())
        raise ValueError(f"pretrained VideoDiT at {cfg.pretrained_path} does not match the config ({lines})")
