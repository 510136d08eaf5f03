"""The small JSON files the project writes and reads back (configs, checkpoint metadata, results,
manifests, cache indexes): written atomically, read with one-line errors.

A file that is missing, unreadable, not JSON or not a JSON object raises the caller's own error
class with a message that names the file, so each command reports it the way it reports its other
bad input (exit 2, no traceback). JSON only: nothing the project reads back is a pickle."""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path


def write_json_atomic(path: str | Path, obj, *, indent: int = 1, sort_keys: bool = False) -> None:
    """Write `obj` to a temp file beside `path`, flush it to disk and rename it over `path`: a reader
    (another process, a re-run after a kill) sees the old file or the new one, never half of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "w") as f:
        f.write(json.dumps(obj, indent=indent, sort_keys=sort_keys) + "\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def read_json_object(path: str | Path, error: Callable[[str], Exception] = ValueError, *,
                     what: str | None = None) -> dict:
    """The JSON object in `path`, or `error(message)` raised; the message starts with `what` (by
    default the path). `error` is an exception class or a function that makes one (to add the
    command's context, e.g. `lambda m: DataError(m, file=path)`)."""
    name = what or str(path)
    try:
        obj = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise error(f"{name} is missing") from None
    except (OSError, ValueError) as e:  # ValueError: JSONDecodeError and UnicodeDecodeError
        raise error(f"{name} is not valid JSON ({e})") from None
    if not isinstance(obj, dict):
        raise error(f"{name} is not a JSON object (got {type(obj).__name__})")
    return obj


def is_json_int(v) -> bool:
    """A JSON integer as `json` loads it: an int that is not a bool (`true` loads as True, an int)."""
    return isinstance(v, int) and not isinstance(v, bool)
