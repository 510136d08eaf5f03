"""How often the 95% intervals of `eval curve --extrapolate` cover the truth, by simulation.

    python scripts/extrapolation_coverage.py --out coverage.json [--repetitions 100] [--seed-sd 0.15]

A known curve, logit(success) = a + b * log2(x / 4000), is "measured" as a cell would be: at each
budget, `--seeds` training seeds, each with its own rate (the curve plus a normal offset of sd
`--seed-sd` in logit, the seed-to-seed spread) and `--episodes` binomial episodes. The trend is
fitted as `eval curve` does, and the script counts how often each interval of the prediction at
twice the last budget contains the true rate there: the mean trend's (cluster bootstrap over
seeds and episodes) and the per-task one's (binomial bootstrap of pooled episodes, which does not
see the seed spread and so should under-cover when --seed-sd > 0). Writes the counts and rates as
JSON; docs/benchmark.md quotes a run.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import numpy as np
from scipy.special import expit

from futureduet.eval.extrapolate import extrapolate
from futureduet.eval.stats import wilson_interval


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--repetitions", type=int, default=100)
    p.add_argument("--resamples", type=int, default=200, help="bootstrap resamples per fit")
    p.add_argument("--budgets", type=float, nargs="+", default=[2000.0, 8000.0])
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--episodes", type=int, default=200, help="per seed and budget")
    p.add_argument("--seed-sd", type=float, default=0.15, help="seed-to-seed spread, sd in logit")
    p.add_argument("--a", type=float, default=0.0)
    p.add_argument("--b", type=float, default=0.35, help="log-odds gained per doubling")
    args = p.parse_args()

    rng = np.random.default_rng(0)
    z = lambda x: args.a + args.b * math.log2(x / 4000.0)
    x_next = 2 * max(args.budgets)
    truth = float(expit(z(x_next)))
    hits = {"mean_trend": 0, "per_task_trend": 0}
    for r in range(args.repetitions):
        points = []
        for x in args.budgets:
            ks = [int(rng.binomial(args.episodes, expit(z(x) + rng.normal(0.0, args.seed_sd)))) for _ in range(args.seeds)]
            n = args.episodes * args.seeds
            points.append({"x": x, "seed_means": [k / args.episodes for k in ks],
                           "pooled": {"successes": sum(ks), "episodes": n},
                           "tasks": {"t": {"successes": sum(ks), "episodes": n}}})
        e = extrapolate(points, 0.99, ["t"], resamples=args.resamples, seed=r)
        for key, trend in (("mean_trend", e), ("per_task_trend", e["per_task"])):
            lo, hi = trend["next_budget"]["ci95"]
            hits[key] += int(lo <= truth <= hi)
    out = {"settings": vars(args), "true_success_at_next_budget": truth, "next_budget": x_next,
           "coverage": {k: {"hits": v, "repetitions": args.repetitions, "rate": v / args.repetitions,
                            "ci95": list(wilson_interval(v, args.repetitions))} for k, v in hits.items()}}
    Path(args.out).write_text(json.dumps(out, indent=2))
    print(json.dumps(out["coverage"], indent=2))


if __name__ == "__main__":
    main()
