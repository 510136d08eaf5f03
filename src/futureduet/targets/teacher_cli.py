"""`futureduet teacher pretrain`: train the embedded V-JEPA-style wrist teacher (see teacher_pretrain.py).

    futureduet teacher pretrain --config tiny --data DATASET [--data DATASET2 ...] --out DIR
                                [--steps 300] [--batch-size 8] [--lr 1e-3] [--seed 0] [--model.<field> V]
                                [--no-progress]

Then: `futureduet cache --config tiny --data DATASET --teacher DIR --out CACHE`, and train with
`futureduet train --config tiny --teacher DIR ...` so the model records which teacher made its targets.
"""

from __future__ import annotations

import difflib
import json
import sys
from dataclasses import dataclass

from tyro.conf import UseAppendAction

from futureduet.configs import ConfigError, FutureDuetConfig
from futureduet.configs.overrides import parse_command
from futureduet.data.errors import DataError
from futureduet.targets.teacher_settings import PretrainSettings


@dataclass(frozen=True, kw_only=True)
class PretrainArgs(PretrainSettings):
    """Pretrain the embedded V-JEPA-style wrist teacher on the wrist cameras of LeRobot datasets."""

    data: UseAppendAction[tuple[str, ...]]  # LeRobot dataset(s) with the wrist camera(s); repeat --data
    out: str
    model: FutureDuetConfig
    config: str = "tiny"
    progress: bool = True  # --no-progress: no tqdm bar (the every-10% log lines stay)


def main(argv: list[str]) -> int:
    if argv and argv[0] not in ("pretrain", "-h", "--help") and difflib.get_close_matches(argv[0], ["pretrain"]):
        print(f"futureduet teacher: unknown command '{argv[0]}'. Did you mean 'pretrain'?", file=sys.stderr)
        return 2
    if not argv or argv[0] != "pretrain":
        print(__doc__.strip(), file=sys.stderr)
        return 2 if argv and argv[0] not in ("-h", "--help") else 0
    try:
        a = parse_command(PretrainArgs, argv[1:], prog="futureduet teacher pretrain", description=PretrainArgs.__doc__)
        from futureduet.targets.teacher_pretrain import pretrain_teacher

        if not a.data:
            raise ConfigError("--data is required: a LeRobot dataset with the config's wrist camera(s); repeat it for more")
        cfg = a.model
        if cfg.wrist.teacher.kind != "tiny_vjepa2":
            raise ConfigError(f"teacher pretrain trains the embedded 'tiny_vjepa2' teacher; config '{cfg.name}' uses "
                              f"'{cfg.wrist.teacher.kind}' (paper teachers are loaded from their released weights)")
        info = pretrain_teacher(cfg, list(a.data), a.out, a, progress=a.progress)
    except (ConfigError, DataError, FileNotFoundError, ValueError) as e:
        print(f"futureduet teacher pretrain: error: {e}", file=sys.stderr)
        return 2
    print(json.dumps({k: info[k] for k in ("steps", "train_loss_first", "train_loss_last", "heldout_loss_init",
                                           "heldout_loss_final", "seconds")}))
    return 0
