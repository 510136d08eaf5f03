"""`futureduet eval curve`: success against a budget (steps, CPU-minutes, demos), with intervals.

    futureduet eval curve --point 600='runs/s600_*/eval' --point 2000='runs/s2000_*/eval' \
        --x-label "training steps" --target 0.9 --out CURVE

Each `--point X=GLOB` is one budget X (a number) and the `eval sim` output directories (one per
training seed) of the models trained with it. Every evaluation must cover the same suite, setting
and tasks; unlike `eval compare`, points may use different evaluation seeds or episode counts
(a budget curve is read point against point, not episode against episode), and the table says
how many episodes each point has. Per point it gives the pooled success over all seeds' episodes
with its 95% Wilson interval, mean ± sd over training seeds, and the per-task pooled rates.

A point can also be one model of a committed `eval compare` output, `X=COMPARE.json#MODEL`: its
pooled row is the same as `eval curve` computes from the runs, so a curve can reuse a published
result whose run directories are gone (per-seed, per-task rates are then the ones compare kept).

Writes CURVE/curve.json, CURVE/curve.md and CURVE/curve.png (mean success with Wilson whiskers,
each training seed as a dot, thin lines per task, the target as a dashed line).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from futureduet.eval.compare import CompareError, compared_model, load_results, pool_runs, run_command


def curve(points: list[tuple[float, str]], x_label: str = "budget", target: float | None = None) -> dict:
    if not points:
        raise CompareError("give at least one --point X=GLOB")
    if len({x for x, _ in points}) != len(points):
        raise CompareError("two --point arguments share one budget; put both globs' runs under one point")
    loaded, pooled = {}, {}  # budget -> eval sim runs; budget -> a row already pooled by `eval compare`
    for x, pattern in points:
        if "#" in pattern:
            kind, row, _, _ = compared_model(pattern)
            pooled[x] = (kind, row)
        else:
            loaded[x] = load_results(pattern)
    kinds = {(r["suite"], r["setting"], tuple(sorted(r["tasks"]))) for runs in loaded.values() for _, r in runs}
    kinds |= {kind for kind, _ in pooled.values()}
    if len(kinds) != 1:
        raise CompareError("the evaluations ran different suites, settings or tasks; a curve needs one of each")
    suite, setting, tasks = next(iter(kinds))
    by_x = {x: pool_runs(runs, tasks) for x, runs in loaded.items()} | {x: row for x, (_, row) in pooled.items()}
    rows = [{"x": x, **by_x[x]} for x in sorted(by_x)]
    return {"suite": suite, "setting": setting, "tasks": list(tasks), "x_label": x_label, "target": target,
            "points": rows}


def _x(x: float) -> str:
    return f"{x:g}"


def markdown(c: dict) -> str:
    lines = [f"### {c['suite']} / {c['setting']}: success against {c['x_label']}", "",
             ("Pooled success over all training seeds' episodes [95% Wilson interval] successes/episodes; "
              "mean ± sd over training seeds; per task the pooled rate."), "",
             f"| {c['x_label']} | seeds | mean ± sd | pooled [95% CI] (episodes) | "
             + " | ".join(c["tasks"]) + " |",
             "|---:|---:|---:|---:|" + "---:|" * len(c["tasks"])]
    for p in c["points"]:
        sd = "" if p["seed_sd"] is None else f" ± {p['seed_sd']:.2f}"
        q = p["pooled"]
        lines.append(f"| {_x(p['x'])} | {len(p['runs'])} | {p['mean_success']:.3f}{sd} | "
                     f"[{q['ci95'][0]:.2f}, {q['ci95'][1]:.2f}] {q['successes']}/{q['episodes']} | "
                     + " | ".join(f"{p['tasks'][t]['successes']}/{p['tasks'][t]['episodes']}" for t in c["tasks"])
                     + " |")
    if c["target"] is not None:
        best = max(c["points"], key=lambda p: p["mean_success"])
        hi = best["pooled"]["ci95"][1]
        verdict = ("reached" if best["pooled"]["ci95"][0] >= c["target"] else
                   "not excluded" if hi >= c["target"] else "not reached: the best point's interval ends below it")
        lines += ["", (f"Target {c['target']:.2f}: {verdict} (best point {_x(best['x'])}: "
                       f"{best['mean_success']:.3f}, upper end {hi:.2f}).")]
    return "\n".join(lines) + "\n"


def plot(c: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = [p["x"] for p in c["points"]]
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    for t in c["tasks"]:
        ax.plot(xs, [p["tasks"][t]["success"] for p in c["points"]], lw=0.8, alpha=0.6, marker=".", label=t)
    means = [p["mean_success"] for p in c["points"]]
    lo = [max(0.0, m - p["pooled"]["ci95"][0]) for m, p in zip(means, c["points"])]
    hi = [max(0.0, p["pooled"]["ci95"][1] - m) for m, p in zip(means, c["points"])]
    ax.errorbar(xs, means, yerr=[lo, hi], color="black", lw=2, capsize=4, marker="o", label="mean (95% Wilson)")
    for p in c["points"]:
        ax.scatter([p["x"]] * len(p["seed_means"]), p["seed_means"], color="black", s=12, alpha=0.5, zorder=3)
    if c["target"] is not None:
        ax.axhline(c["target"], color="tab:red", ls="--", lw=1, label=f"target {c['target']:.2f}")
    ax.set_xlabel(c["x_label"])
    ax.set_ylabel("success")
    ax.set_ylim(0, 1.05)
    ax.set_title(f"{c['suite']} / {c['setting']}")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: lines reach every corner
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _point_arg(s: str) -> tuple[float, str]:
    x, sep, pattern = s.partition("=")
    try:
        value = float(x)
    except ValueError:
        value = None
    if not sep or not pattern or value is None:
        raise argparse.ArgumentTypeError(f"--point {s!r}: expected X=GLOB with a number X (e.g. 2000='runs/s2000_*/eval')")
    return value, pattern


def add_parser(sub) -> None:
    s = sub.add_parser("curve", help="success against a budget (steps, minutes, demos) from eval sim results")
    s.add_argument("--point", action="append", type=_point_arg, required=True, metavar="X=GLOB",
                   help="a budget and the eval sim output directories of its models (one per training seed), "
                   "or X=COMPARE.json#MODEL for one model of an `eval compare` output; repeat")
    s.add_argument("--x-label", default="budget", help="what X is, for the table and the plot")
    s.add_argument("--target", type=float, default=None, help="a success target to draw and check against")
    s.add_argument("--out", required=True, help="output directory (curve.json, curve.md, curve.png)")


def run(args) -> int:
    return run_command("curve", lambda: curve(args.point, args.x_label, args.target), args.out, markdown, plot)
