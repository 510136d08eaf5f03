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
    paper: float | None = None  # the paper's mean success (%) for this arm (RoboTwin 2.0, randomized)

    def switches(self) -> tuple:
        """What makes the model: two arms (of any study) with equal switches train the same model."""
        return (self.pathway, self.wrist_target, tuple(self.main_targets), self.wrist_encoder)

    def config(self, preset):
        """The arm's model: its switches on `preset` (a preset name, or a config such as a preset
        with `study run --model.<field>` overrides)."""
        base = get_config(preset) if isinstance(preset, str) else preset
        return variant(base, pathway=self.pathway, wrist_target=self.wrist_target,
                       main_targets=self.main_targets, wrist_encoder=self.wrist_encoder,
                       name=f"{base.name}-{self.name}")


@dataclass(frozen=True)
class StudySpec:
    name: str
    description: str
    arms: tuple[Arm, ...]
    # `--budget-hours` drops arms in this order when even one seed does not fit: the main
    # comparison's two ends are kept longest.
    drop_order: tuple[str, ...] = ()
    # The paper's claims as (lower, higher) arm pairs; `study report` measures each one.
    orderings: tuple[tuple[str, str], ...] = ()
    # Main effects of a factorial design, (label, arms without the factor, arms with it): each
    # side pools arms that differ only in the other factors, so an effect uses every arm's
    # episodes at once and has a narrower interval than any one ordering.
    effects: tuple[tuple[str, tuple[str, ...], tuple[str, ...]], ...] = ()
    paper_source: str = ""

    def arm_with_switches(self, switches: tuple) -> Arm | None:
        return next((a for a in self.arms if a.switches() == switches), None)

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
        Arm("main-only", "no wrist views (main camera only)", "none", "none", RGB, paper=34.3),
        Arm("unified", "wrist views tiled into the VideoDiT image, future RGB on all tiles (Fast-WAM)", "unified", "rgb",
            RGB, paper=55.8),
        Arm("separate", "separate lightweight wrist pathway, no wrist future target", "separate", "none", RGB,
            paper=60.9),
        Arm("separate-rgb", "separate pathway + future wrist RGB (training-only predictor)", "separate", "rgb", RGB,
            paper=64.1),
        Arm("separate-latent", "separate pathway + future teacher latents (FutureDuet's wrist side)", "separate",
            "latent", RGB, paper=69.7),
        Arm("heavy-encoder", "the frozen teacher deployed as the wrist encoder, no wrist future target", "separate",
            "none", RGB, wrist_encoder="teacher", paper=63.2),
    ),
    drop_order=("heavy-encoder", "separate-rgb", "separate", "unified"),
    # Sec. "Why use a separate wrist pathway?": each step of Fig. 4, main only and the unified pathway
    # (Fast-WAM) against separate + latents, and the heavy encoder.
    orderings=(("main-only", "unified"), ("unified", "separate"), ("separate", "separate-rgb"),
               ("separate-rgb", "separate-latent"), ("main-only", "separate-latent"), ("unified", "separate-latent"),
               ("heavy-encoder", "separate-latent")),
    paper_source="Fig. 4",
)

_MAIN = (("rgb", RGB), ("mask", ("rgb", "mask")), ("skeleton", ("rgb", "skeleton")),
         ("mask+skeleton", ("rgb", "mask", "skeleton")))
# Tab. "Factorial study", Avg. column.
_TAB3 = {"unified": (71.0, 72.5, 72.7, 73.5), "separate": (76.0, 77.8, 77.5, 80.3)}

# Paper Tab. "Factorial study": four main-view target sets x {unified future-RGB, separate
# future-latent} wrist pathways.
FACTORIAL = StudySpec(
    "factorial",
    "main-view targets {rgb, +mask, +skeleton, +both} x wrist pathway {unified RGB, separate latent}",
    tuple(
        Arm(f"{wrist}-{name}", f"main targets {'+'.join(t)}, {wrist} wrist pathway",
            "unified" if wrist == "unified" else "separate", "rgb" if wrist == "unified" else "latent", t,
            paper=_TAB3[wrist][i])
        for wrist in ("unified", "separate") for i, (name, t) in enumerate(_MAIN)
    ),
    drop_order=("unified-skeleton", "unified-mask", "separate-skeleton", "separate-mask", "unified-mask+skeleton",
                "unified-rgb"),
    # Each target adds under each pathway, both add most, and the separate pathway is ahead at
    # every target set.
    orderings=tuple((f"{w}-{lo}", f"{w}-{hi}") for w in ("unified", "separate")
                    for lo, hi in (("rgb", "mask"), ("rgb", "skeleton"), ("rgb", "mask+skeleton"),
                                   ("mask", "mask+skeleton"), ("skeleton", "mask+skeleton")))
              + tuple((f"unified-{name}", f"separate-{name}") for name, _ in _MAIN),
    # The 2 x 2 x 2 design's main effects (pathway, mask, skeleton), each averaged over the other
    # two factors, and any main-view target against RGB alone.
    effects=(
        ("separate pathway (over unified), every target set",
         tuple(f"unified-{n}" for n, _ in _MAIN), tuple(f"separate-{n}" for n, _ in _MAIN)),
        ("masks (with over without), both pathways and skeleton settings",
         tuple(f"{w}-{n}" for w in ("unified", "separate") for n in ("rgb", "skeleton")),
         tuple(f"{w}-{n}" for w in ("unified", "separate") for n in ("mask", "mask+skeleton"))),
        ("skeletons (with over without), both pathways and mask settings",
         tuple(f"{w}-{n}" for w in ("unified", "separate") for n in ("rgb", "mask")),
         tuple(f"{w}-{n}" for w in ("unified", "separate") for n in ("skeleton", "mask+skeleton"))),
        ("any main-view target (over RGB alone), both pathways",
         ("unified-rgb", "separate-rgb"),
         tuple(f"{w}-{n}" for w in ("unified", "separate") for n in ("mask", "skeleton", "mask+skeleton"))),
    ),
    paper_source="Tab. 3",
)

# The paper's headline comparison (its RoboTwin50 summary table, randomized column: Fast-WAM 91.8,
# FutureDuet 94.1; clean 91.9 and 94.2): the full model against the Fast-WAM-style baseline, i.e.
# the `fastwam-tiny*` presets (the `unified` + future-RGB + RGB-only variant of `tiny*`, the
# factorial's `unified-rgb`) against `tiny*` (its `separate-mask+skeleton`). Runs of those two
# factorial arms merge into this study (`study report`), and back.
BASELINE = StudySpec(
    "baseline",
    "FutureDuet (separate latent wrist pathway, RGB + mask + skeleton main targets) against the Fast-WAM-style "
    "baseline (wrists tiled into the VideoDiT image, future RGB only)",
    (
        Arm("fastwam", "the Fast-WAM-style baseline: fastwam-tiny*, wrist views tiled into the VideoDiT image, "
            "future RGB on all tiles", "unified", "rgb", RGB, paper=91.8),
        Arm("futureduet", "FutureDuet: tiny*, separate wrist pathway with future teacher latents, main targets "
            "RGB + masks + skeletons", "separate", "latent", ("rgb", "mask", "skeleton"), paper=94.1),
    ),
    orderings=(("fastwam", "futureduet"),),
    paper_source="summary table, randomized",
)

STUDIES = {s.name: s for s in (WRIST, FACTORIAL, BASELINE)}


def get_study(name: str) -> StudySpec:
    if name not in STUDIES:
        raise ValueError(f"unknown study '{name}'; studies: {sorted(STUDIES)}")
    return STUDIES[name]


def preset_for_suite(suite) -> str:
    """The tiny preset whose cameras and action size match an embedded-benchmark suite."""
    return "tiny-bimanual" if suite.action_dim == 14 else "tiny"
