"""`futureduet bench <what> ...`: benchmarks that write JSON (never timed tests)."""

from __future__ import annotations

import importlib
import sys

BENCHES = {
    "latency": "futureduet.bench.latency",
    "sim": "futureduet.bench.sim_bench",
    "data": "futureduet.bench.data_bench",
    "train": "futureduet.bench.train_bench",
    "serve": "futureduet.bench.serve_bench",
    "precision": "futureduet.bench.precision_check",
    "against": "futureduet.bench.against",
}


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help") or argv[0] not in BENCHES:
        if argv and argv[0] not in ("-h", "--help"):
            print(f"futureduet bench: unknown benchmark '{argv[0]}'", file=sys.stderr)
        print("usage: futureduet bench {" + ",".join(BENCHES) + "} [args]", file=sys.stderr)
        return 0 if not argv or argv[0] in ("-h", "--help") else 2
    return int(importlib.import_module(BENCHES[argv[0]]).main(argv[1:]) or 0)
