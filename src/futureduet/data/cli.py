"""`futureduet data stats|convert` (a cached episode's contact sheet: `futureduet cache show`).

    futureduet data stats DATASET [--config NAME] [--model.<field> V] [--action-mode M] [--state-mode M]
                                  [--out FILE] [--skip-bad-episodes]
    futureduet data convert robotwin SRC_TASK_DIR --out DATASET [--episodes N] [--size H W]
    futureduet data convert libero FILE.hdf5 [FILE.hdf5 ...] --out DATASET [--size H W]

Exit code 2 with a one-line reason (naming episode and file) for bad input.
"""

from __future__ import annotations

import argparse
import difflib
import sys
from dataclasses import dataclass
from typing import Annotated

import tyro

from futureduet.configs import ConfigError, FutureDuetConfig
from futureduet.data.errors import DataError
from futureduet.data.normalization import NormStatsError


@dataclass(frozen=True)
class StatsArgs:
    """Normalisation statistics of a dataset (written to DATASET/meta/norm_stats.json by default)."""

    dataset: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="DATASET")]
    model: FutureDuetConfig
    config: str = "tiny"  # preset or config.json whose action_key/state_key to use
    action_key: str | None = None  # default: the config's action_key
    state_key: str | None = None  # default: the config's state_key
    action_mode: str = "zscore"  # zscore|minmax|identity, or one per dim, comma-separated
    state_mode: str = "zscore"
    out: str | None = None  # default: DATASET/meta/norm_stats.json
    skip_bad_episodes: bool = False


def _stats(argv: list[str]) -> int:
    from futureduet.configs.overrides import parse_command
    from futureduet.data.stats import dataset_stats, default_stats_path

    a = parse_command(StatsArgs, argv, prog="futureduet data stats", description="normalisation statistics")
    norm, bad = dataset_stats(a.dataset, action_key=a.action_key or a.model.action_key,
                              state_key=a.state_key or a.model.state_key, action_mode=a.action_mode,
                              state_mode=a.state_mode, skip_bad=a.skip_bad_episodes)
    out = norm.save(a.out or default_stats_path(a.dataset))
    for b in bad:
        print(f"skipped {b}", file=sys.stderr)
    print(f"wrote {out} ({norm!r}){f'; skipped {len(bad)} bad episode(s)' if bad else ''}")
    return 0


def _show(argv: list[str]) -> int:
    # The contact sheet shows cached targets, so it lives with the cache format in targets/.
    raise DataError("`data show` moved: use `futureduet cache show CACHE|DATASET --episode E --out FILE.png "
                    "[--config NAME]`")


def _convert(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="futureduet data convert", description="convert to LeRobot v3.0")
    p.add_argument("source", choices=["robotwin", "libero"])
    p.add_argument("inputs", nargs="+", help="robotwin: a task/config dir; libero: *_demo.hdf5 files")
    p.add_argument("--out", required=True)
    p.add_argument("--episodes", type=int, default=None, help="robotwin: first N episodes only")
    p.add_argument("--size", type=int, nargs=2, default=None, metavar=("H", "W"), help="resize camera frames")
    p.add_argument("--instruction", choices=["seen", "unseen"], default="seen", help="robotwin instruction pool")
    a = p.parse_args(argv)
    if a.source == "robotwin":
        from futureduet.data.convert_robotwin import convert_robotwin

        if len(a.inputs) != 1:
            raise DataError("robotwin conversion takes one task directory (holding data/ and instructions/)")
        info = convert_robotwin(a.inputs[0], a.out, episodes=a.episodes, size=a.size, pool=a.instruction)
    else:
        from futureduet.data.convert_libero import convert_libero

        info = convert_libero(a.inputs, a.out, size=a.size)
    print(f"wrote {a.out}: {info['total_episodes']} episodes, {info['total_frames']} frames")
    return 0


COMMANDS = {"stats": _stats, "show": _show, "convert": _convert}


def main(argv: list[str]) -> int:
    if argv and argv[0] not in COMMANDS and not argv[0].startswith("-"):
        close = difflib.get_close_matches(argv[0], list(COMMANDS), n=1)
        if close:
            print(f"futureduet data: unknown command '{argv[0]}'. Did you mean '{close[0]}'?", file=sys.stderr)
            return 2
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in COMMANDS:
        print(__doc__.strip(), file=sys.stderr if argv and argv[0] not in ("-h", "--help") else sys.stdout)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    try:
        return COMMANDS[argv[0]](argv[1:])
    except (DataError, ConfigError, NormStatsError, FileNotFoundError) as e:
        print(f"futureduet data {argv[0]}: error: {e}", file=sys.stderr)
        return 2
