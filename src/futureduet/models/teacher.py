"""Frozen video teacher (V-JEPA 2 / 2.1) producing future-clip latents for the wrist objective.

The teacher is training-only (its latents are cached offline), except in the paper's "deployed
heavy encoder" variant, where it is the deployed wrist encoder. For the cache, token maps are
average-pooled to `pool_grid` per temporal tubelet and layer-normalised (parameter-free), the usual
JEPA target normalisation, so cached targets stay small and well scaled (`encode_clip`). As the
deployed encoder it reads every token, with the same normalisation (`encode_full`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from einops import rearrange
from torch import nn

from futureduet.configs.schema import TeacherConfig

_IMAGENET_MEAN = (0.485, 0.456, 0.406)
_IMAGENET_STD = (0.229, 0.224, 0.225)


def tiny_vjepa2_config(cfg: TeacherConfig):
    from transformers import VJEPA2Config

    return VJEPA2Config(
        crop_size=cfg.crop_size,
        frames_per_clip=cfg.frames_per_clip,
        tubelet_size=cfg.tubelet_size,
        patch_size=cfg.patch_size,
        hidden_size=cfg.hidden_size,
        num_attention_heads=cfg.num_attention_heads,
        num_hidden_layers=cfg.num_hidden_layers,
        pred_hidden_size=max(32, cfg.hidden_size // 2),
        pred_num_attention_heads=cfg.num_attention_heads,
        pred_num_hidden_layers=1,
    )


class VideoTeacher(nn.Module):
    """Wraps a V-JEPA encoder: `encode_clip(frames (B, T, 3, H, W) in [-1, 1]) -> (B, N, D)`."""

    def __init__(self, cfg: TeacherConfig):
        super().__init__()
        self.cfg = cfg
        self.backbone, self.kind = _load_backbone(cfg)
        self.backbone.requires_grad_(False)
        self.backbone.eval()
        self.register_buffer("mean", torch.tensor(_IMAGENET_MEAN).view(1, 1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(_IMAGENET_STD).view(1, 1, 3, 1, 1), persistent=False)

    @property
    def hidden_size(self) -> int:
        return self.cfg.hidden_size

    def train(self, mode: bool = True):  # the teacher is frozen: keep it in eval mode
        super().train(mode)
        self.backbone.eval()
        return self

    def tokens(self, frames: torch.Tensor) -> torch.Tensor:
        """Raw teacher tokens (B, T', gh, gw, D) for frames (B, T, 3, H, W) in [-1, 1]."""
        b, t = frames.shape[:2]
        c = self.cfg.crop_size
        x = frames.flatten(0, 1)
        if x.shape[-2:] != (c, c):
            x = F.interpolate(x.float(), size=(c, c), mode="bilinear", antialias=True, align_corners=False)
        x = x.view(b, t, 3, c, c)
        x = ((x + 1) / 2 - self.mean) / self.std
        if t % self.cfg.tubelet_size:
            raise ValueError(f"teacher clip length {t} must be a multiple of tubelet_size {self.cfg.tubelet_size}")
        if self.kind == "hf":
            out = self.backbone(pixel_values_videos=x, skip_predictor=True).last_hidden_state
        else:  # torch-hub V-JEPA 2.1 encoders take (B, C, T, H, W)
            out = self.backbone(x.transpose(1, 2))
        g = c // self.cfg.patch_size
        return rearrange(out, "b (t h w) d -> b t h w d", t=t // self.cfg.tubelet_size, h=g, w=g)

    @torch.no_grad()
    def encode_clip(self, frames: torch.Tensor) -> torch.Tensor:
        """Cached-target form: pooled to `pool_grid` per tubelet, (B, T' * pool cells, D)."""
        return self.pool(self.tokens(frames))

    @torch.no_grad()
    def encode_full(self, frames: torch.Tensor) -> torch.Tensor:
        """Deployed-encoder form: every token, layer-normalised like the targets, (B, T' * gh * gw, D).
        Pooling exists only to keep the offline cache small; nothing is cached at deployment."""
        x = self.tokens(frames).flatten(1, 3).float()
        return F.layer_norm(x, x.shape[-1:])

    def pool(self, tok: torch.Tensor) -> torch.Tensor:
        b, t = tok.shape[:2]
        x = rearrange(tok, "b t h w d -> (b t) d h w")
        x = F.adaptive_avg_pool2d(x.float(), self.cfg.pool_grid)
        x = rearrange(x, "(b t) d h w -> b (t h w) d", b=b, t=t)
        return F.layer_norm(x, x.shape[-1:])


def _load_backbone(cfg: TeacherConfig):
    if cfg.kind in ("vjepa2", "tiny_vjepa2"):
        from transformers import VJEPA2Model

        if cfg.pretrained_path:
            model = VJEPA2Model.from_pretrained(cfg.pretrained_path)
            got = model.config.hidden_size
            if got != cfg.hidden_size:
                raise ValueError(
                    f"teacher at {cfg.pretrained_path} has hidden_size {got}, config says {cfg.hidden_size}"
                )
            return model, "hf"
        if cfg.kind == "vjepa2":
            raise ValueError(
                "teacher kind 'vjepa2' needs wrist.teacher.pretrained_path: a local copy of a V-JEPA 2 "
                "checkpoint (e.g. facebook/vjepa2-vitl-fpc64-256); weights are never downloaded"
            )
        return VJEPA2Model(tiny_vjepa2_config(cfg)), "hf"
    if cfg.kind == "vjepa2_1":
        if not cfg.pretrained_path or not cfg.weights_path:
            raise ValueError(
                "teacher kind 'vjepa2_1' needs wrist.teacher.pretrained_path (a local checkout of the "
                "facebookresearch/vjepa2 repository) and wrist.teacher.weights_path (its checkpoint file)"
            )
        model = torch.hub.load(cfg.pretrained_path, cfg.hub_entry, source="local", pretrained=False)
        if isinstance(model, tuple):  # hub entries return (encoder, predictor)
            model = model[0]
        state = torch.load(cfg.weights_path, map_location="cpu", weights_only=True)
        for key in ("target_encoder", "ema_encoder", "encoder"):
            if isinstance(state, dict) and key in state:
                state = state[key]
                break
        state = {k.removeprefix("module.").removeprefix("backbone."): v for k, v in state.items()}
        model.load_state_dict(state, strict=True)
        return model, "hub"
    raise ValueError(f"unknown teacher kind {cfg.kind!r}")


def build_teacher(cfg: TeacherConfig) -> VideoTeacher:
    return VideoTeacher(cfg)
