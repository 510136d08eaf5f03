"""Registry of named presets.

- `paper-robotwin`, `paper-libero`: the paper's settings (Wan2.2-TI2V-5B VideoDiT, 1B ActionDiT).
- `fastwam-*`: the unified Fast-WAM-style baseline: all views tiled into one image, one
  future-RGB objective, no wrist pathway, no masks or skeletons.
- `tiny*`: 2-core-CPU sizes for the embedded benchmark, with a pixel-space codec (tiny only).
Every ablation switch (wrist pathway, wrist target, main targets, deployed heavy encoder) can be
applied to any preset with `variant()` or from the command line (`--wrist.pathway unified`).
"""

from __future__ import annotations

import dataclasses
import difflib
from collections.abc import Callable

from futureduet.configs.schema import (
    ActionDiTConfig,
    AdapterConfig,
    AuxConfig,
    CodecConfig,
    ConfigError,
    FutureDuetConfig,
    TeacherConfig,
    VideoDiTConfig,
    WristConfig,
)

_REGISTRY: dict[str, Callable[[], FutureDuetConfig]] = {}


def register_config(name: str):
    def deco(fn: Callable[[], FutureDuetConfig]):
        if name in _REGISTRY:
            raise ConfigError(f"preset '{name}' is registered twice")
        _REGISTRY[name] = fn
        return fn

    return deco


def list_configs() -> list[str]:
    return sorted(_REGISTRY)


def get_config(name: str) -> FutureDuetConfig:
    if name not in _REGISTRY:
        close = difflib.get_close_matches(name, list(_REGISTRY), n=3, cutoff=0.4)
        hint = f" Did you mean {', '.join(repr(c) for c in close)}?" if close else ""
        raise ConfigError(f"unknown preset '{name}'.{hint} Known presets: {', '.join(list_configs())}")
    cfg = _REGISTRY[name]()
    return dataclasses.replace(cfg, name=name).validate()


def variant(
    cfg: FutureDuetConfig,
    *,
    pathway: str | None = None,
    wrist_target: str | None = None,
    main_targets: tuple[str, ...] | None = None,
    wrist_encoder: str | None = None,
    name: str | None = None,
) -> FutureDuetConfig:
    """Apply the paper's ablation switches to any preset."""
    wrist = cfg.wrist
    if pathway is not None:
        wrist = dataclasses.replace(wrist, pathway=pathway)
    if wrist_target is not None:
        wrist = dataclasses.replace(wrist, target=wrist_target)
    if wrist_encoder is not None:
        wrist = dataclasses.replace(wrist, encoder=wrist_encoder)
    out = dataclasses.replace(
        cfg,
        wrist=wrist,
        main_targets=tuple(main_targets) if main_targets is not None else cfg.main_targets,
        name=name or cfg.name,
    )
    return out.validate()


def _unified(cfg: FutureDuetConfig) -> FutureDuetConfig:
    return variant(cfg, pathway="unified", wrist_target="rgb", main_targets=("rgb",))


# ----------------------------------------------------------------------------- paper presets
def _paper_video() -> VideoDiTConfig:
    # Wan2.2-TI2V-5B: 48 latent channels, patch (1,2,2), hidden 3072, FFN 14336, 24x128 heads, 30 layers.
    return VideoDiTConfig()


def _paper_action() -> ActionDiTConfig:
    return ActionDiTConfig(hidden_dim=1024, ffn_dim=4096, num_attention_heads=24, attention_head_dim=128)


@register_config("paper-robotwin")
def paper_robotwin() -> FutureDuetConfig:
    return FutureDuetConfig(
        action_dim=14,
        state_dim=14,
        horizon=32,
        video_stride=4,
        main_image_size=(256, 320),
        video=_paper_video(),
        action=_paper_action(),
        codec=CodecConfig(kind="wan_vae", latent_channels=48, spatial_factor=16, temporal_factor=4),
        wrist=WristConfig(
            pathway="separate",
            target="latent",
            num_views=2,
            image_size=(128, 160),
            teacher=TeacherConfig(kind="vjepa2_1", hidden_size=1024, frames_per_clip=16, crop_size=384),
        ),
        adapters=AdapterConfig(),
        aux=AuxConfig(map_size=(128, 160)),
        replan_steps=24,
        main_camera_key="observation.images.cam_high",
        wrist_camera_keys=("observation.images.cam_left_wrist", "observation.images.cam_right_wrist"),
    )


@register_config("paper-libero")
def paper_libero() -> FutureDuetConfig:
    return FutureDuetConfig(
        action_dim=7,
        state_dim=8,
        horizon=32,
        video_stride=4,
        main_image_size=(224, 224),
        video=_paper_video(),
        action=_paper_action(),
        codec=CodecConfig(kind="wan_vae", latent_channels=48, spatial_factor=16, temporal_factor=4),
        wrist=WristConfig(
            pathway="separate",
            target="latent",
            num_views=1,
            image_size=(224, 224),
            teacher=TeacherConfig(kind="vjepa2_1", hidden_size=1024, frames_per_clip=16, crop_size=384),
        ),
        adapters=AdapterConfig(),
        aux=AuxConfig(map_size=(112, 112)),
        replan_steps=10,
        main_camera_key="observation.images.image",
        wrist_camera_keys=("observation.images.wrist_image",),
    )


@register_config("fastwam-robotwin")
def fastwam_robotwin() -> FutureDuetConfig:
    return _unified(paper_robotwin())


@register_config("fastwam-libero")
def fastwam_libero() -> FutureDuetConfig:
    return _unified(paper_libero())


# ----------------------------------------------------------------------------- tiny presets
def _tiny(num_views: int, action_dim: int, state_dim: int, wrist_keys: tuple[str, ...]) -> FutureDuetConfig:
    return FutureDuetConfig(
        action_dim=action_dim,
        state_dim=state_dim,
        horizon=16,
        video_stride=2,
        main_image_size=(64, 64),
        text_len=16,
        text_encoder="minilm",
        video=VideoDiTConfig(
            num_attention_heads=4,
            attention_head_dim=32,
            in_channels=48,
            out_channels=48,
            text_dim=384,  # all-MiniLM-L6-v2 token embeddings
            freq_dim=64,
            ffn_dim=256,
            num_layers=4,
            rope_max_seq_len=256,
        ),
        action=ActionDiTConfig(
            hidden_dim=64, ffn_dim=128, num_attention_heads=4, attention_head_dim=32, freq_dim=64, rope_max_seq_len=256
        ),
        # Pixel-space codec: 4x4 space-to-depth (48 channels), mean over 4 video frames. Tiny only.
        codec=CodecConfig(kind="pixel", latent_channels=48, spatial_factor=4, temporal_factor=4),
        wrist=WristConfig(
            pathway="separate",
            target="latent",
            num_views=num_views,
            image_size=(64, 64),
            history=4,
            # = replan_steps: a plain openpi client (one frame per 8 executed actions) gives the
            # model the same wrist history as one that sends every frame (docs/deployment.md).
            history_stride=8,
            encoder_dim=64,
            encoder_layers=1,
            encoder_heads=2,
            patch_size=16,
            tubelet_size=2,
            predictor_dim=64,
            predictor_layers=2,
            predictor_heads=2,
            rgb_target_size=(16, 16),
            rgb_target_frames=4,
            rgb_patch_size=4,
            teacher=TeacherConfig(
                kind="tiny_vjepa2",
                hidden_size=64,
                frames_per_clip=8,
                tubelet_size=2,
                crop_size=64,
                patch_size=16,
                pool_grid=(2, 2),
                num_hidden_layers=2,
                num_attention_heads=4,
            ),
        ),
        adapters=AdapterConfig(
            num_task_tokens=8, num_int_tokens=8, dim=64, num_heads=2, task_layers=1, int_layers=1, duet_layers=1
        ),
        aux=AuxConfig(dpt_layers=(0, 1, 2, 3), dpt_features=32, dpt_reassemble_dims=(16, 32, 48, 64), map_size=(32, 32)),
        num_inference_steps=10,
        replan_steps=8,
        main_camera_key="observation.images.main",
        wrist_camera_keys=wrist_keys,
        state_key="observation.state",
        action_key="action",
    )


_MW_WRIST = ("observation.images.wrist",)
_BI_WRIST = ("observation.images.wrist_left", "observation.images.wrist_right")


@register_config("tiny")
def tiny() -> FutureDuetConfig:
    """Embedded Meta-World setting: main + one wrist camera, 4-D actions (xyz delta + gripper)."""
    return _tiny(1, 4, 4, _MW_WRIST)


@register_config("tiny-bimanual")
def tiny_bimanual() -> FutureDuetConfig:
    """Embedded robosuite two-arm setting: main + both wrist cameras, 14-D actions and state."""
    return _tiny(2, 14, 14, _BI_WRIST)


@register_config("fastwam-tiny")
def fastwam_tiny() -> FutureDuetConfig:
    return _unified(tiny())


@register_config("fastwam-tiny-bimanual")
def fastwam_tiny_bimanual() -> FutureDuetConfig:
    return _unified(tiny_bimanual())


@register_config("tiny-heavy-encoder")
def tiny_heavy_encoder() -> FutureDuetConfig:
    """The paper's 'deployed heavy encoder' variant: the frozen teacher is the deployed wrist encoder."""
    return variant(tiny(), wrist_encoder="teacher", wrist_target="none")


def miniature(cfg: FutureDuetConfig) -> FutureDuetConfig:
    """The same structure (cameras, action/state sizes, pathway, targets, codec kind, teacher kind)
    at CPU-test sizes: how the paper presets' code paths are exercised without their weights."""
    t = tiny()
    views = cfg.wrist.num_views
    main = (64, 64) if cfg.codec.kind == "pixel" else (64, 96)
    codec = cfg.codec
    if codec.kind == "wan_vae":
        codec = dataclasses.replace(
            codec, pretrained_path=None, vae_base_dim=8, vae_decoder_base_dim=8, vae_dim_mult=(1, 2, 2, 2),
            vae_num_res_blocks=1, latent_channels=48,
        )
    teacher = t.wrist.teacher  # a tiny random VJEPA2 of the real transformers class stands in for V-JEPA 2.x
    wrist = dataclasses.replace(
        t.wrist,
        pathway=cfg.wrist.pathway,
        target=cfg.wrist.target,
        encoder=cfg.wrist.encoder,
        num_views=views,
        image_size=(32, 48) if codec.kind == "wan_vae" else (64, 64),
        teacher=dataclasses.replace(teacher, crop_size=32),
        rgb_target_size=(16, 16),
    )
    return dataclasses.replace(
        cfg,
        name=f"{cfg.name}-miniature",
        horizon=16,
        video_stride=2 if codec.kind == "pixel" else 4,
        main_image_size=main,
        text_len=8,
        video=dataclasses.replace(t.video, in_channels=codec.latent_channels, out_channels=codec.latent_channels),
        action=t.action,
        codec=codec,
        wrist=wrist,
        adapters=t.adapters,
        aux=dataclasses.replace(t.aux, map_size=(16, 24) if codec.kind == "wan_vae" else (32, 32)),
        replan_steps=8,
        num_inference_steps=4,
    ).validate()
