"""`futureduet eval curve`: success against a budget (steps, CPU-minutes, demos), with intervals.

    futureduet eval curve --point 600='runs/s600_*/eval' --point 2000='runs/s2000_*/eval' \
        --x-label "training steps" --target 0.9 --out CURVE
    futureduet eval curve --point futureduet:2000='fd2k_*/eval' --point fastwam:2000='fw2k_*/eval' \
        --point futureduet:8000='fd8k_*/eval' --point fastwam:8000='fw8k_*/eval' --out CURVE

Each `--point X=GLOB` is one budget X (a number) and the `eval sim` output directories (one per
training seed) of the models trained with it. Every evaluation must cover the same suite, setting
and tasks; unlike `eval compare`, points may use different evaluation seeds or episode counts
(a budget curve is read point against point, not episode against episode), and the table says
how many episodes each point has. Per point it gives the pooled success over all seeds' episodes
with its 95% Wilson interval, mean ± sd over training seeds, and the per-task pooled rates.

A point can also be one model of a committed `eval compare` output, `X=COMPARE.json#MODEL`: its
pooled row is the same as `eval curve` computes from the runs, so a curve can reuse a published
result whose run directories are gone (per-seed, per-task rates are then the ones compare kept).

Several models on one curve: name each point's model, `--point MODEL:X=GLOB` (e.g.
`futureduet:2000=... --point fastwam:2000=...`); each model is one series, in the order first
named. The difference of two models at one budget, episode against episode, is `eval compare`.

With `--target T --extrapolate`, each series also gets a trend (`eval/extrapolate.py`): a
logistic fit of success in log2 budget, the budget at which it meets T with a cluster-bootstrap
interval, and its prediction at twice the last budget. It answers "what would the target take?"
as a planning figure, never as a result; the plot then has a log2 budget axis and the fit dashed.

Writes CURVE/curve.json, CURVE/curve.md and CURVE/curve.png (mean success with Wilson whiskers,
each training seed as a dot, the target as a dashed line; with one model also a thin line per
task, with several one coloured line per model).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from futureduet.eval import extrapolate as trend
from futureduet.eval.compare import CompareError, compared_model, load_results, pool_runs, run_command


def curve(points: list[tuple[float, str]] | list[tuple[str, float, str]], x_label: str = "budget",
          target: float | None = None, extrapolate: bool = False, resamples: int = trend.RESAMPLES) -> dict:
    """Points are (X, GLOB) or (MODEL, X, GLOB); MODEL "" is the one unnamed series. With
    `extrapolate` (which needs a target) each series also gets its fitted trend."""
    if not points:
        raise CompareError("give at least one --point X=GLOB")
    if extrapolate and target is None:
        raise CompareError("--extrapolate needs --target: the trend is read as the budget that meets it")
    points = [p if len(p) == 3 else ("", *p) for p in points]
    if len({(m, x) for m, x, _ in points}) != len(points):
        raise CompareError("two --point arguments share one budget (of one model); put both globs' runs under one point")
    models = list(dict.fromkeys(m for m, _, _ in points))
    if "" in models and len(models) > 1:
        raise CompareError("name the model of every --point (MODEL:X=GLOB) or of none")
    loaded, pooled = {}, {}  # (model, budget) -> eval sim runs / a row already pooled by `eval compare`
    for m, x, pattern in points:
        if "#" in pattern:
            kind, row, _, _ = compared_model(pattern)
            pooled[m, x] = (kind, row)
        else:
            loaded[m, x] = load_results(pattern)
    kinds = {(r["suite"], r["setting"], tuple(sorted(r["tasks"]))) for runs in loaded.values() for _, r in runs}
    kinds |= {kind for kind, _ in pooled.values()}
    if len(kinds) != 1:
        raise CompareError("the evaluations ran different suites, settings or tasks; a curve needs one of each")
    suite, setting, tasks = next(iter(kinds))
    by_key = {k: pool_runs(runs, tasks) for k, runs in loaded.items()} | {k: row for k, (_, row) in pooled.items()}
    rows = [{**({"model": m} if m else {}), "x": x, **by_key[m, x]}
            for m, x in sorted(by_key, key=lambda k: (models.index(k[0]), k[1]))]
    out = {"suite": suite, "setting": setting, "tasks": list(tasks), "x_label": x_label, "target": target,
           **({"models": models} if models != [""] else {}), "points": rows}
    if extrapolate:
        try:
            out["extrapolation"] = {m: trend.extrapolate(pts, target, list(tasks), resamples) for m, pts in _series(out).items()}
        except trend.ExtrapolationError as e:
            raise CompareError(str(e)) from None
    return out


def _series(c: dict) -> dict[str, list[dict]]:
    """Model name ("" when unnamed) -> its points in budget order."""
    out: dict[str, list[dict]] = {}
    for p in c["points"]:
        out.setdefault(p.get("model", ""), []).append(p)
    return out


def _x(x: float) -> str:
    return f"{x:g}"


def markdown(c: dict) -> str:
    named = "models" in c
    lines = [f"### {c['suite']} / {c['setting']}: success against {c['x_label']}", "",
             ("Pooled success over all training seeds' episodes [95% Wilson interval] successes/episodes; "
              "mean ± sd over training seeds; per task the pooled rate."), "",
             ("| model " if named else "") + f"| {c['x_label']} | seeds | mean ± sd | pooled [95% CI] (episodes) | "
             + " | ".join(c["tasks"]) + " |",
             ("|---" if named else "") + "|---:|---:|---:|---:|" + "---:|" * len(c["tasks"])]
    for p in c["points"]:
        sd = "" if p["seed_sd"] is None else f" ± {p['seed_sd']:.2f}"
        q = p["pooled"]
        lines.append((f"| {p['model']} " if named else "") + f"| {_x(p['x'])} | {len(p['runs'])} | "
                     f"{p['mean_success']:.3f}{sd} | "
                     f"[{q['ci95'][0]:.2f}, {q['ci95'][1]:.2f}] {q['successes']}/{q['episodes']} | "
                     + " | ".join(f"{p['tasks'][t]['successes']}/{p['tasks'][t]['episodes']}" for t in c["tasks"])
                     + " |")
    if c["target"] is not None:
        lines.append("")
        for m, pts in _series(c).items():
            best = max(pts, key=lambda p: p["mean_success"])
            hi = best["pooled"]["ci95"][1]
            verdict = ("reached" if best["pooled"]["ci95"][0] >= c["target"] else
                       "not excluded" if hi >= c["target"] else "not reached: the best point's interval ends below it")
            lines.append(f"Target {c['target']:.2f}{f' ({m})' if m else ''}: {verdict} (best point {_x(best['x'])}: "
                         f"{best['mean_success']:.3f}, upper end {hi:.2f}).")
    for m, e in c.get("extrapolation", {}).items():
        lines += ["", trend.sentence(e, c["x_label"], m)]
    return "\n".join(lines) + "\n"


def plot(c: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = _series(c)
    trends = c.get("extrapolation", {})
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    if trends:  # a trend in log2 budget reads as a straight-ish line on a log2 axis
        ax.set_xscale("log", base=2)
    if len(series) == 1:  # one model: its tasks as thin lines beneath the mean
        pts = next(iter(series.values()))
        for t in c["tasks"]:
            ax.plot([p["x"] for p in pts], [p["tasks"][t]["success"] for p in pts], lw=0.8, alpha=0.6, marker=".",
                    label=t)
    # Models side by side: a small x offset keeps whiskers and seed dots at one budget apart.
    span = max(p["x"] for p in c["points"]) - min(p["x"] for p in c["points"]) or 1.0
    for i, (m, pts) in enumerate(series.items()):
        color = "black" if len(series) == 1 else f"C{i}"
        shift = (i - (len(series) - 1) / 2) * 0.012
        doublings = shift * 4  # on the log2 axis: ~0.05 of a doubling between series
        xs = [p["x"] * 2 ** doublings if trends else p["x"] + shift * span for p in pts]
        means = [p["mean_success"] for p in pts]
        lo = [max(0.0, v - p["pooled"]["ci95"][0]) for v, p in zip(means, pts)]
        hi = [max(0.0, p["pooled"]["ci95"][1] - v) for v, p in zip(means, pts)]
        ax.errorbar(xs, means, yerr=[lo, hi], color=color, lw=2, capsize=4, marker="o",
                    label=f"{m + ': ' if m else ''}mean (95% Wilson)")
        for x, p in zip(xs, pts):
            ax.scatter([x] * len(p["seed_means"]), p["seed_means"], color=color, s=12, alpha=0.5, zorder=3)
        if m in trends:
            e = trends[m]
            last = e["budgets"][-1]
            reach = e["x_at_target"] if e["x_at_target"] is not None else math.inf
            fx, fy, fy_tasks = trend.curve_points(e, min(max(reach * 1.2, 4 * last), 64 * last))
            name = m + ": " if m else ""
            ax.plot(fx, fy, color=color, ls="--", lw=1, label=f"{name}trend of the mean (extrapolated)")
            if fy_tasks is not None:
                ax.plot(fx, fy_tasks, color=color, ls=":", lw=1.2, label=f"{name}mean of the per-task trends")
            nb = e["next_budget"]
            ax.errorbar([nb["x"] * 2 ** doublings], [nb["success"]], yerr=[[nb["success"] - nb["ci95"][0]], [nb["ci95"][1] - nb["success"]]],
                        color=color, fmt="x", capsize=3, alpha=0.7, label=f"{name}trend's prediction at 2x the last budget")
    if c["target"] is not None:
        ax.axhline(c["target"], color="tab:red", ls="--", lw=1, label=f"target {c['target']:.3g}")
    ax.set_xlabel(c["x_label"])
    ax.set_ylabel("success")
    ax.set_ylim(0, 1.05)
    ax.set_title(f"{c['suite']} / {c['setting']}")
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: lines reach every corner
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _point_arg(s: str) -> tuple[str, float, str]:
    head, sep, pattern = s.partition("=")
    model, _, x = head.rpartition(":")
    try:
        value = float(x)
    except ValueError:
        value = None
    if not sep or not pattern or value is None or (":" in head and not model):
        raise argparse.ArgumentTypeError(f"--point {s!r}: expected [MODEL:]X=GLOB with a number X "
                                         f"(e.g. 2000='runs/s2000_*/eval' or futureduet:2000='runs/fd2000_*/eval')")
    return model, value, pattern


def add_parser(sub) -> None:
    s = sub.add_parser("curve", help="success against a budget (steps, minutes, demos) from eval sim results")
    s.add_argument("--point", action="append", type=_point_arg, required=True, metavar="[MODEL:]X=GLOB",
                   help="a budget and the eval sim output directories of its models (one per training seed), "
                   "or X=COMPARE.json#MODEL for one model of an `eval compare` output; repeat. With MODEL: "
                   "one series per model on the same axes")
    s.add_argument("--x-label", default="budget", help="what X is, for the table and the plot")
    s.add_argument("--target", type=float, default=None, help="a success target to draw and check against")
    s.add_argument("--extrapolate", action="store_true",
                   help="fit logit(success) linear in log2(budget) per series and report the budget that meets "
                   "--target (95%% cluster bootstrap over seeds and episodes) and the prediction at twice the "
                   "last budget: a planning figure, not a result")
    s.add_argument("--resamples", type=int, default=trend.RESAMPLES,
                   help="bootstrap resamples of --extrapolate (seeded, so a rerun gives the same interval)")
    s.add_argument("--out", required=True, help="output directory (curve.json, curve.md, curve.png)")


def run(args) -> int:
    return run_command("curve", lambda: curve(args.point, args.x_label, args.target, args.extrapolate, args.resamples), args.out, markdown, plot)
