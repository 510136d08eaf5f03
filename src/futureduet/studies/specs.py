"""Study definitions: each arm is a set of ablation switches (`configs.presets.variant`) applied
to the suite's tiny preset, so arms differ only where the paper's study says they do."""

from __future__ import annotations

from dataclasses import dataclass

from futureduet.configs import get_config
from futureduet.configs.presets import variant


@dataclass(frozen=True)
class Arm:
    name: str
    description: str
    pathway: str
    wrist_target: str
    main_targets: tuple[str, ...]
    wrist_encoder: str = "online"

    def config(self, preset: str):
        return variant(get_config(preset), pathway=self.pathway, wrist_target=self.wrist_target,
                       main_targets=self.main_targets, wrist_encoder=self.wrist_encoder,
                       name=f"{preset}-{self.name}")


@dataclass(frozen=True)
class StudySpec:
    name: str
    description: str
    arms: tuple[Arm, ...]
    # `--budget-hours` drops arms in this order when even one seed does not fit: the main
    # comparison's two ends are kept longest.
    drop_order: tuple[str, ...] = ()

    def arm(self, name: str) -> Arm:
        for a in self.arms:
            if a.name == name:
                return a
        raise ValueError(f"study '{self.name}' has no arm '{name}'; arms: {[a.name for a in self.arms]}")


RGB = ("rgb",)

# Paper Sec. "Why use a separate wrist pathway?": main-view supervision is RGB-only throughout;
# wrist access, pathway separation, then the wrist future target under the fixed pathway, and
# the deployed heavy encoder for the efficiency comparison.
WRIST = StudySpec(
    "wrist",
    "wrist-pathway study (RGB-only main view): access, separation, future target, heavy encoder",
    (
        Arm("main-only", "no wrist views (main camera only)", "none", "none", RGB),
        Arm("unified", "wrist views tiled into the VideoDiT image, future RGB on all tiles (Fast-WAM)", "unified", "rgb", RGB),
        Arm("separate", "separate lightweight wrist pathway, no wrist future target", "separate", "none", RGB),
        Arm("separate-rgb", "separate pathway + future wrist RGB (training-only predictor)", "separate", "rgb", RGB),
        Arm("separate-latent", "separate pathway + future teacher latents (FutureDuet's wrist side)", "separate", "latent", RGB),
        Arm("heavy-encoder", "the frozen teacher deployed as the wrist encoder, no wrist future target", "separate",
            "none", RGB, wrist_encoder="teacher"),
    ),
    drop_order=("heavy-encoder", "separate-rgb", "separate", "unified"),
)

_MAIN = (("rgb", RGB), ("mask", ("rgb", "mask")), ("skeleton", ("rgb", "skeleton")),
         ("mask+skeleton", ("rgb", "mask", "skeleton")))

# Paper Tab. "Factorial study": four main-view target sets x {unified future-RGB, separate
# future-latent} wrist pathways.
FACTORIAL = StudySpec(
    "factorial",
    "main-view targets {rgb, +mask, +skeleton, +both} x wrist pathway {unified RGB, separate latent}",
    tuple(
        Arm(f"{wrist}-{name}", f"main targets {'+'.join(t)}, {wrist} wrist pathway",
            "unified" if wrist == "unified" else "separate", "rgb" if wrist == "unified" else "latent", t)
        for wrist in ("unified", "separate") for name, t in _MAIN
    ),
    drop_order=("unified-skeleton", "unified-mask", "separate-skeleton", "separate-mask", "unified-mask+skeleton",
                "unified-rgb"),
)

STUDIES = {s.name: s for s in (WRIST, FACTORIAL)}


def get_study(name: str) -> StudySpec:
    if name not in STUDIES:
        raise ValueError(f"unknown study '{name}'; studies: {sorted(STUDIES)}")
    return STUDIES[name]


def preset_for_suite(suite) -> str:
    """The tiny preset whose cameras and action size match an embedded-benchmark suite."""
    return "tiny-bimanual" if suite.action_dim == 14 else "tiny"
