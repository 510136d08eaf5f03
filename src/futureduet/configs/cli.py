"""`futureduet configs list | show NAME [--model.<field> VALUE ...]` (`--config NAME` works for NAME)."""

from __future__ import annotations

import json
import sys

from futureduet.configs import ConfigError, list_configs


def main(argv: list[str]) -> int:
    if not argv or argv[0] == "list":
        print("\n".join(list_configs()))
        return 0
    if argv[0] == "show" and len(argv) >= 2:
        from futureduet.configs.overrides import apply_overrides, load_config

        rest = argv[1:]  # `show NAME ...` or `show --config NAME ...`: the preset first
        if rest[0] == "--config" and len(rest) > 1:
            name, rest = rest[1], rest[2:]
        elif rest[0].startswith("--config="):
            name, rest = rest[0].split("=", 1)[1], rest[1:]
        else:
            name, rest = rest[0], rest[1:]
        try:
            cfg = apply_overrides(load_config(name), rest, prog=f"futureduet configs show {name}")
            print(json.dumps(cfg.to_dict(), indent=2))
        except ConfigError as e:
            print(f"futureduet configs show: error: {e}", file=sys.stderr)
            return 2
        return 0
    print("usage: futureduet configs list | show NAME [--model.<field> VALUE ...]", file=sys.stderr)
    return 2
