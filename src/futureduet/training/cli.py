"""`futureduet train`: train FutureDuet from a laptop CPU to a multi-node cluster.

    futureduet train --config tiny --data DATASET --cache CACHE --out RUN [--steps N] [overrides]
    futureduet train --config tiny --out RUN --steps 20            # fake batches, no data needed
    futureduet train --config tiny --out RUN --resume              # newest complete checkpoint
    accelerate launch --config_file configs/accelerate/ddp.yaml -m futureduet train --config ...

`--config` is a preset name (`futureduet configs list`) or a config.json; every TrainConfig field
(training/config.py) and every model field (`--model.<section>.<field>`) can be overridden, see
`futureduet train --config tiny --help`. `--teacher DIR` is short for
`--model.wrist.teacher.pretrained-path DIR` (the teacher whose latents the cache holds).

Threads: on CPU, tiny models spend more time in OpenMP spin-waits than in arithmetic when a
second thread competes with other busy processes (we measured ~5x slower steps with 2 threads
than with 1 on a loaded 2-core machine), so tiny-sized runs default to 1 intra-op thread;
`--threads N` overrides (use all cores on an idle machine with a bigger model).

Exit codes: 0 done, 2 bad input, 3 stopped on non-finite losses, 4 GPU out of memory, 130 interrupted.
"""

from __future__ import annotations

import sys


def _pop_option(argv: list[str], name: str) -> tuple[str | None, list[str]]:
    out, value, i = [], None, 0
    while i < len(argv):
        a = argv[i]
        if a == name and i + 1 < len(argv):
            value, i = argv[i + 1], i + 2
            continue
        if a.startswith(name + "="):
            value, i = a.split("=", 1)[1], i + 1
            continue
        out.append(a)
        i += 1
    return value, out


def parse_args(argv: list[str]):
    """TrainConfig from the command line (the preset first, then tyro over everything)."""
    import dataclasses
    from pathlib import Path

    import tyro

    from futureduet.configs.overrides import load_config, refuse_set, with_teacher
    from futureduet.training.config import TrainConfig
    from futureduet.training.recipe import recipe_for

    refuse_set(list(argv), "futureduet train")
    name, rest = _pop_option(list(argv), "--config")
    teacher, rest = _pop_option(rest, "--teacher")
    out, _ = _pop_option(list(rest), "--out")
    if name is None and "--resume" in rest and out and (Path(out) / "train_config.json").is_file():
        # `--resume` alone continues the run with the config it was started with.
        import json

        default = TrainConfig.from_dict(json.loads((Path(out) / "train_config.json").read_text()))
    else:
        model = load_config(name or "tiny")
        default = TrainConfig(model=model, **recipe_for(model))  # tiny sizes: the CPU recipe (docs/recipe.md)
    default = dataclasses.replace(default, model=with_teacher(default.model, teacher))
    cfg = tyro.cli(TrainConfig, default=default, args=rest, prog="futureduet train",
                   description="train a FutureDuet model (docs/training.md). Also: --config PRESET|config.json "
                               "(the model, default tiny; `futureduet configs list`), --teacher DIR "
                               "(= --model.wrist.teacher.pretrained-path DIR).")
    return cfg.validate()


def default_threads(cfg) -> int | None:
    """1 thread for tiny-sized models on CPU (see the module docstring); None: torch's default."""
    import torch

    if torch.cuda.is_available():
        return None
    from futureduet.training.recipe import is_tiny

    return 1 if is_tiny(cfg.model) else None


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    from futureduet.configs import ConfigError
    from futureduet.data.errors import DataError
    from futureduet.training.checkpointing import ResumeError

    try:
        cfg = parse_args(argv)
    except (ConfigError, FileNotFoundError, ValueError) as e:
        print(f"futureduet train: error: {e}", file=sys.stderr)
        return 2
    import torch

    threads = cfg.threads if cfg.threads is not None else default_threads(cfg)
    if threads:
        torch.set_num_threads(threads)
    from futureduet.training.trainer import train

    try:
        return train(cfg)
    except (ResumeError, ConfigError, DataError, FileNotFoundError) as e:
        print(f"futureduet train: error: {e}", file=sys.stderr)
        return 2
