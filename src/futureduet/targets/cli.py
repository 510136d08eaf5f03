"""`futureduet cache ...`: build, verify or look at the offline target cache.

    futureduet cache --config NAME --data DATASET --out CACHE [--model.<field> V] [--workers K]
                     [--episodes-per-shard N] [--teacher DIR] [--sam3 DIR --vocabulary FILE] [--robot FILE]
                     [--skip-bad-episodes] [--no-progress]
    futureduet cache verify CACHE [--config NAME] [--data DATASET] [--no-checksum]
    futureduet cache show CACHE|DATASET --episode E --out FILE.png [--cache CACHE] [--config NAME]

Model fields are spelt as in every command (configs/overrides.py): `--config NAME|config.json`
plus `--model.<field> VALUE`. Multi-machine / multi-GPU: `accelerate launch -m futureduet cache ...`
runs one rank per process; each rank builds shards rank::world. Exit codes: 0 ok, 1 verify found
problems, 2 bad input.
"""

from __future__ import annotations

import difflib
import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import tyro

from futureduet.configs import ConfigError, FutureDuetConfig
from futureduet.configs.overrides import parse_command
from futureduet.data.errors import DataError


@dataclass(frozen=True)
class BuildArgs:
    """Build (or finish) the offline target cache of a dataset for a model config."""

    config: str  # preset name or config.json
    data: str  # LeRobot dataset directory
    out: str  # cache directory (created; finished shards are kept)
    model: FutureDuetConfig
    teacher: str | None = None  # teacher checkpoint dir (sets wrist.teacher.pretrained_path)
    workers: int = 1  # local processes
    episodes_per_shard: int = 4
    batch_size: int = 16  # windows per codec/teacher call
    sam3: str | None = None  # local SAM 3 checkpoint, used when the dataset has no oracle/ masks
    vocabulary: str | None = None  # JSON: task -> [object phrase, target phrase]
    robot: str | None = None  # robot JSON (URDF + joints + camera) for skeletons without oracle/
    skip_bad_episodes: bool = False  # skip (and list) episodes that fail checks
    device: str = "cpu"
    # torch intra-op threads (1 is fastest on a busy CPU: tiny ops lose to thread contention)
    threads: int | None = None
    progress: bool = True  # --no-progress: no tqdm bar over the shards


@dataclass(frozen=True)
class VerifyArgs:
    """Check a cache before training: complete, uncorrupted and (given --config/--data) current."""

    cache: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="CACHE")]
    model: FutureDuetConfig
    config: str | None = None  # also check the cache is current for this config
    data: str | None = None  # also check the cache is current for this dataset
    teacher: str | None = None  # the teacher the cache was built with (as `cache --teacher`)
    checksum: bool = True  # --no-checksum: sizes and fingerprints only, no sha256 pass


@dataclass(frozen=True)
class ShowArgs:
    """One PNG contact sheet of an episode and its cached targets."""

    path: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="CACHE|DATASET")]  # cache or dataset directory
    episode: int
    out: str
    model: FutureDuetConfig
    cache: str | None = None
    config: str | None = None  # camera roles; enables decoding cached latents
    rows: int = 6


def _build(argv: list[str]) -> int:
    from futureduet.targets.build import build_cache

    a = parse_command(BuildArgs, argv, prog="futureduet cache", description=BuildArgs.__doc__)
    _teacher_must_exist(a)
    cfg = a.model
    if a.threads:
        import torch

        torch.set_num_threads(a.threads)
    if cfg.separate_wrist and cfg.wrist.target == "latent" and not cfg.wrist.teacher.pretrained_path:
        print("warning: wrist.teacher.pretrained_path is unset: the wrist targets come from a RANDOMLY "
              "initialised teacher. Pretrain one (`futureduet teacher pretrain`) and pass --teacher DIR.",
              file=sys.stderr)
    t0 = time.perf_counter()
    summary = build_cache(cfg, a.data, a.out, episodes_per_shard=a.episodes_per_shard, workers=a.workers,
                          batch_size=a.batch_size, sam3_path=a.sam3, vocabulary=a.vocabulary, robot=a.robot,
                          skip_bad=a.skip_bad_episodes, device=a.device, progress=a.progress)
    summary["seconds"] = round(time.perf_counter() - t0, 2)
    print(json.dumps(summary))
    return 0


def _model_needs_config(argv: list[str], a, prog: str) -> None:
    # These commands check against (or draw with) a model only when --config names one.
    if a.config is None and any(w.startswith("--model.") for w in argv):
        raise ConfigError(f"{prog}: --model.<field> overrides need --config NAME (the model they change)")
    if a.config is None and getattr(a, "teacher", None) is not None:
        raise ConfigError(f"{prog}: --teacher sets a model field: it needs --config NAME (the model it changes)")


def _teacher_must_exist(a) -> None:
    # The path is part of the config fingerprint: a mistyped or unmounted --teacher made verify call
    # a good cache stale, and made a build fail deep inside transformers with a traceback.
    if a.teacher is not None and not Path(a.teacher).is_dir():
        raise DataError(f"--teacher {a.teacher}: no such directory (the teacher checkpoint the cache is "
                        f"built with, written by `futureduet teacher pretrain`)")


def _verify(argv: list[str]) -> int:
    from futureduet.targets.build import verify_cache

    a = parse_command(VerifyArgs, argv, prog="futureduet cache verify", description=VerifyArgs.__doc__)
    _model_needs_config(argv, a, "cache verify")
    _teacher_must_exist(a)
    problems = verify_cache(a.cache, a.model if a.config else None, a.data, checksum=a.checksum)
    if problems:
        print(f"cache {a.cache}: {len(problems)} problem(s)", file=sys.stderr)
        for line in problems:
            print(f"  - {line}", file=sys.stderr)
        return 1
    print(f"cache {a.cache}: ok")
    return 0


def _show(argv: list[str]) -> int:
    from futureduet.targets.show import show_episode

    a = parse_command(ShowArgs, argv, prog="futureduet cache show", description=ShowArgs.__doc__)
    _model_needs_config(argv, a, "cache show")
    out = show_episode(a.path, a.episode, a.out, cache=a.cache, config=a.model if a.config else None, rows=a.rows)
    print(f"wrote {out}")
    return 0


VERBS = ("build", "verify", "show")


def main(argv: list[str]) -> int:
    argv = list(argv)
    if argv and not argv[0].startswith("-") and argv[0] not in VERBS:  # `cache verfy ...`
        close = difflib.get_close_matches(argv[0], VERBS, n=1)
        hint = f" Did you mean '{close[0]}'?" if close else f" (verbs: {', '.join(VERBS)}; build takes only options)"
        print(f"futureduet cache: unknown verb '{argv[0]}'.{hint}", file=sys.stderr)
        return 2
    verb, rest = (argv[0], argv[1:]) if argv and argv[0] in VERBS else ("build", argv)
    try:
        return {"build": _build, "verify": _verify, "show": _show}[verb](rest)
    except (ConfigError, DataError, FileNotFoundError) as e:
        print(f"futureduet cache{'' if verb == 'build' else ' ' + verb}: error: {e}", file=sys.stderr)
        return 2
