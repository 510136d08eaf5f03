"""`futureduet <group> ...`: dispatch to each part's own `main(argv)`."""

from __future__ import annotations

import importlib
import os
import signal
import sys

GROUPS = {
    "sim": ("futureduet.sim.cli", "embedded benchmark: demos, show"),
    "eval": ("futureduet.eval.cli", "evaluate a policy: eval sim"),
    "data": ("futureduet.data.cli", "datasets: stats, convert"),
    "cache": ("futureduet.targets.cli", "build / verify / show offline target caches"),
    "teacher": ("futureduet.targets.teacher_cli", "pretrain the embedded V-JEPA-style teacher"),
    "train": ("futureduet.training.cli", "train a FutureDuet model"),
    "serve": ("futureduet.serving.cli", "openpi-compatible policy server"),
    "bench": ("futureduet.bench.cli", "benchmarks that write JSON"),
    "study": ("futureduet.studies.cli", "controlled studies: wrist pathway, factorial"),
    "diagnose": ("futureduet.diagnostics.cli", "attention readout and K/V intervention diagnostics"),
    "demo": ("futureduet.demo", "the embedded main job end to end"),
    "configs": ("futureduet.configs.cli", "list or show presets"),
}


def _usage() -> str:
    lines = ["usage: futureduet <group> [args...]", "", "groups:"]
    lines += [f"  {name:<8} {desc}" for name, (_, desc) in GROUPS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    if argv is None:  # the process's entry point (console script or python -m futureduet)
        try:
            return _dispatch(sys.argv[1:])
        finally:
            # Only interpreter clean-up (atexit: logging, renderers, worker pools) runs after this;
            # a second Ctrl-C landing there printed an "Exception ignored in atexit callback" traceback.
            signal.signal(signal.SIGINT, signal.SIG_IGN)
    return _dispatch(list(argv))


def quiet_hub_progress(argv: list[str]) -> None:
    """With --no-progress, also silence Hugging Face's bars (e.g. transformers' "Loading weights"
    when an eval worker loads the text encoder). Set before the group imports transformers, and in
    the environment, so worker processes inherit it."""
    if "--no-progress" in argv:
        os.environ["HF_HUB_DISABLE_PROGRESS_BARS"] = "1"


def _dispatch(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(_usage())
        return 0
    group, rest = argv[0], argv[1:]
    if group not in GROUPS:
        import difflib

        close = difflib.get_close_matches(group, list(GROUPS), n=1)
        hint = f" Did you mean '{close[0]}'?" if close else ""
        print(f"futureduet: unknown command '{group}'.{hint}\n\n{_usage()}", file=sys.stderr)
        return 2
    quiet_hub_progress(rest)
    module = importlib.import_module(GROUPS[group][0])
    return int(module.main(rest) or 0)
