"""The one command-line grammar for a model config, shared by every command that takes one.

    --config NAME|config.json|RUN_DIR     the model: a preset (`futureduet configs list`) or a saved config
    --model.<section>.<field> VALUE       any model field, e.g. --model.wrist.pathway unified,
                                          --model.main-targets rgb mask, --model.loss.lambda-mask 0.5
    --teacher DIR                         short for --model.wrist.teacher.pretrained-path DIR

`futureduet train` spells its model fields the same way (its TrainConfig holds the model under
`model`). Each command declares its options as a frozen dataclass with `config: str` and
`model: FutureDuetConfig` fields and calls `parse_command`: the preset is read first (tyro needs a
concrete default to print the preset's values in `--help`), then tyro parses every word, so a typo
gets tyro's "Perhaps you meant" and a bad value names its field. The old `--set a.b=V` override is
refused with the new spelling of what was asked.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TypeVar

from futureduet.configs.presets import get_config
from futureduet.configs.schema import ConfigError, FutureDuetConfig
from futureduet.json_files import read_json_object

T = TypeVar("T")


def load_config(name_or_path: str) -> FutureDuetConfig:
    """A preset by name, or a config.json (or a directory holding one, e.g. a checkpoint)."""
    p = Path(name_or_path)
    if p.suffix == ".json" or p.is_file() or (p / "config.json").is_file():
        f = p / "config.json" if p.is_dir() else p
        if not f.is_file():
            raise ConfigError(f"config file {f} not found")
        return FutureDuetConfig.from_dict(read_json_object(f, ConfigError)).validate()
    return get_config(name_or_path)


def with_teacher(cfg: FutureDuetConfig, path: str | None) -> FutureDuetConfig:
    """`cfg` whose wrist teacher is read from `path` (unchanged when `path` is empty)."""
    if not path:
        return cfg
    t = dataclasses.replace(cfg.wrist.teacher, pretrained_path=str(path))
    return dataclasses.replace(cfg, wrist=dataclasses.replace(cfg.wrist, teacher=t)).validate()


def option_value(argv: list[str], name: str) -> str | None:
    """The value of `name VALUE` or `name=VALUE` in argv (the last one wins, as in tyro), else None."""
    value = None
    for i, a in enumerate(argv):
        if a == name and i + 1 < len(argv):
            value = argv[i + 1]
        elif a.startswith(name + "="):
            value = a.split("=", 1)[1]
    return value


def refuse_set(argv: list[str], prog: str) -> None:
    """ConfigError naming the new spelling when argv uses the removed `--set FIELD=VALUE`."""
    for i, a in enumerate(argv):
        if a == "--set" or a.startswith("--set="):
            item = a.split("=", 1)[1] if "=" in a else (argv[i + 1] if i + 1 < len(argv) else "FIELD=VALUE")
            field, _, value = item.partition("=")
            new = f"--model.{field.replace('_', '-')} {value or 'VALUE'}"
            raise ConfigError(f"{prog}: --set was removed; every command spells a model field as "
                              f"`--config NAME --model.<field> VALUE`: here `{new}`")


def split_model_words(argv: list[str], prog: str) -> tuple[list[str], list[str]]:
    """(`--model.<field> VALUE...` words, the rest) for an argparse command that takes the common
    model grammar beside its own options; refuses `--set` (ConfigError)."""
    refuse_set(list(argv), prog)
    model, rest, take = [], [], False
    for a in argv:
        if a.startswith("--"):
            take = a.startswith("--model.")
        (model if take else rest).append(a)
    return model, rest


def apply_overrides(cfg: FutureDuetConfig, argv: list[str], prog: str = "futureduet") -> FutureDuetConfig:
    """`cfg` with `--model.<field> VALUE` words applied and validated (the same words as any command)."""

    @dataclasses.dataclass(frozen=True)
    class _Model:
        model: FutureDuetConfig

    refuse_set(list(argv), prog)
    import tyro

    return tyro.cli(_Model, default=_Model(cfg), args=list(argv), prog=prog).model.validate()


def parse_command(cls: type[T], argv: list[str], *, prog: str, description: str | None = None) -> T:
    """Parse `argv` into the dataclass `cls` (fields `config` and `model`, optionally `teacher`):
    the model is `--config` (or the field's default) with every `--model.*` override applied,
    then `--teacher`, validated. Fields without a default are required on the command line."""
    import tyro

    argv = list(argv)
    refuse_set(argv, prog)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    name = option_value(argv, "--config") or fields["config"].default
    if name is dataclasses.MISSING or name is None:
        name = "tiny"  # only the default shown in --help; the command decides what a missing --config means
    required = {n: tyro.MISSING for n, f in fields.items()
                if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING}
    default = cls(**{**required, "model": load_config(name)})
    args = tyro.cli(cls, default=default, args=argv, prog=prog, description=description)
    model = args.model
    if "teacher" in fields:
        model = with_teacher(model, args.teacher)
    return dataclasses.replace(args, model=model.validate())
