"""`futureduet eval compare`: models side by side from their `eval sim` results, with intervals.

    futureduet eval compare --model futureduet=runs/fd_s*/eval --model fastwam=runs/fw_s*/eval --out CMP

Each `--model NAME=GLOB` names one model and the `eval sim` output directories (one per training
seed) that evaluated it. Every evaluation of every model must cover the same suite, setting, tasks
and per-task seeds (`eval sim --seeds-from` makes them so): a comparison on different episodes is
refused, not reported. Per task and model the table gives:

* the pooled rate over all seeds' episodes with its 95% Wilson interval (`eval/stats.py`);
* mean ± sd over training seeds (seed-to-seed spread, the part Wilson does not see).

Per pair of models (each against the first) it gives the difference of mean success over tasks
with a 95% interval: Newcombe's hybrid score interval (method 10) for each task's difference of
two independent proportions, combined as the mean of the task differences with the half-widths
added in quadrature (tasks are independent episodes). An ordering is called "separated" only
when that interval excludes 0. That interval sees evaluation noise only; beside it, with >= 2
training seeds per model, `over_seeds` is Welch's t interval for the difference of the seed means
(each seed's mean success over tasks): it sees seed-to-seed spread too, at the cost of few degrees
of freedom, and is the stricter test. Each difference also carries two planning figures
(eval/power.py): `episodes_to_separate`, the evaluation episodes per model, and
`over_seeds.seeds_to_separate`, the training seeds per model, at which the measured difference
and spread would separate at 95%: what the next run needs, not a result.

A model can also be one model of an earlier comparison, `--model NAME=COMPARE.json#MODEL` (its
run directories may be gone): its pooled row is used as it is, and it must have met the same
episodes, which compare.json records as `task_seeds`. A compare.json written before that field is
matched on suite, setting, tasks and episodes per task and run, and the output lists it under
`seeds_not_recorded` (the table says so too).

Writes CMP/compare.json, CMP/compare.md and CMP/compare.png (per-task bars with Wilson whiskers).
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import statistics
import sys
from pathlib import Path

from futureduet.eval.power import MAX_SEEDS, TIE, episodes_to_separate, seeds_to_separate_welch
from futureduet.eval.stats import wilson_interval
from futureduet.json_files import is_json_int, read_json_object


class CompareError(ValueError):
    """The evaluations cannot be compared (missing, different episodes, bad --model)."""


def load_results(pattern: str) -> list[tuple[str, dict]]:
    """(directory, results) of every `eval sim` output that `pattern` matches, sorted by path."""
    dirs = sorted(glob.glob(pattern))
    out = []
    for d in dirs:
        f = Path(d) / "results.json" if Path(d).is_dir() else Path(d)
        if f.is_file():
            r = read_json_object(f, CompareError)
            check_results(f, r)
            out.append((str(f.parent), r))
    if not out:
        raise CompareError(f"'{pattern}' matches no eval sim output (a directory holding results.json)")
    return out


def _is_rate(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and 0.0 <= x <= 1.0


def check_results(f: Path, r: dict) -> None:
    """Refuse a results.json whose counts cannot be pooled, naming the file, task and field, before
    any arithmetic on them (a hand-edited or truncated file otherwise fails deep in the statistics)."""
    if not {"suite", "setting", "tasks", "mean_success"} <= set(r):
        raise CompareError(f"{f} is not an `eval sim` results.json (needs suite, setting, tasks, mean_success)")
    if not isinstance(r["tasks"], dict) or not r["tasks"]:
        raise CompareError(f"{f}: 'tasks' must be a non-empty object of task -> counts")
    if not _is_rate(r["mean_success"]):
        raise CompareError(f"{f}: mean_success must be a number in [0, 1], got {r['mean_success']!r}")
    seeds = r.get("task_seeds")
    if seeds is not None and not isinstance(seeds, dict):
        raise CompareError(f"{f}: task_seeds must be an object of task -> list of seeds")
    for t, v in r["tasks"].items():
        where = f"{f}: task {t!r}"
        if not isinstance(v, dict) or not {"success", "successes", "episodes"} <= set(v):
            raise CompareError(f"{where} needs success, successes and episodes")
        k, n = v["successes"], v["episodes"]
        if not (is_json_int(k) and is_json_int(n) and n >= 1 and 0 <= k <= n):
            raise CompareError(f"{where}: need integers 0 <= successes <= episodes, episodes >= 1; got "
                               f"successes={k!r}, episodes={n!r}")
        if not _is_rate(v["success"]) or abs(v["success"] - k / n) > 1e-3:  # eval sim rounds to 4 places
            raise CompareError(f"{where}: success {v['success']!r} is not successes / episodes = {k}/{n}")
        if seeds is not None:
            s = seeds.get(t)
            if not isinstance(s, list) or len(s) != n or not all(is_json_int(x) for x in s):
                raise CompareError(f"{where}: task_seeds must list one integer seed per episode ({n})")


def _episodes_key(r: dict) -> tuple:
    return (r["suite"], r["setting"], tuple((t, tuple(s)) for t, s in sorted(r["task_seeds"].items())))


def pool_runs(runs: list[tuple[str, dict]], tasks) -> dict:
    """One model's training seeds pooled: per task and overall the pooled rate with its Wilson
    interval, and the mean ± sd over seeds (the spread Wilson does not see)."""
    row: dict[str, dict] = {}
    for t in tasks:
        k = sum(r["tasks"][t]["successes"] for _, r in runs)
        n = sum(r["tasks"][t]["episodes"] for _, r in runs)
        per_seed = [r["tasks"][t]["success"] for _, r in runs]
        lo, hi = wilson_interval(k, n)
        row[t] = {"success": k / n, "successes": k, "episodes": n, "ci95": [lo, hi],
                  "seed_mean": statistics.fmean(per_seed),
                  "seed_sd": statistics.stdev(per_seed) if len(per_seed) > 1 else None}
    means = [r["mean_success"] for _, r in runs]
    k = sum(v["successes"] for v in row.values())
    n = sum(v["episodes"] for v in row.values())
    return {"runs": [d for d, _ in runs], "tasks": row,
            "mean_success": statistics.fmean(v["success"] for v in row.values()),
            "seed_means": means, "seed_sd": statistics.stdev(means) if len(means) > 1 else None,
            "pooled": {"successes": k, "episodes": n, "ci95": list(wilson_interval(k, n))}}


def newcombe_diff(k1: int, n1: int, k2: int, n2: int) -> tuple[float, float, float]:
    """(p1 - p2, low, high): Newcombe's hybrid score interval for a difference of proportions."""
    p1, p2 = k1 / n1, k2 / n2
    l1, u1 = wilson_interval(k1, n1)
    l2, u2 = wilson_interval(k2, n2)
    d = p1 - p2
    return d, d - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2), d + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2)


def combine_task_differences(parts: list[tuple[float, float, float]]) -> tuple[float, tuple[float, float]]:
    """Per-task (diff, low, high) -> (mean diff, (low, high)): the mean of the task differences with
    the half-widths added in quadrature (tasks are independent episodes)."""
    d = statistics.fmean(p[0] for p in parts)
    lo = d - math.sqrt(sum((p[0] - p[1]) ** 2 for p in parts)) / len(parts)
    hi = d + math.sqrt(sum((p[2] - p[0]) ** 2 for p in parts)) / len(parts)
    return d, (lo, hi)


def welch_seed_diff(a: list[float], b: list[float]) -> dict | None:
    """Welch's two-sample t interval (95%, scipy) for mean(a) - mean(b), a and b the per-training-
    seed mean successes of two models; None unless both have >= 2 seeds. Seeds with no spread in
    either model leave the t interval undefined: ci95 None, not separated."""
    if len(a) < 2 or len(b) < 2:
        return None
    from scipy import stats

    d = statistics.fmean(a) - statistics.fmean(b)
    out = {"mean_diff": d, "seeds": [len(a), len(b)], "ci95": None, "df": None, "separated": False,
           "seeds_to_separate": None}
    if statistics.variance(a) + statistics.variance(b) == 0:
        return out
    res = stats.ttest_ind(a, b, equal_var=False)
    ci = res.confidence_interval(0.95)
    lo, hi = float(ci.low), float(ci.high)
    return {**out, "ci95": [lo, hi], "df": float(res.df), "separated": lo > 0 or hi < 0,
            "seeds_to_separate": seeds_to_separate_welch(d, statistics.stdev(a), statistics.stdev(b))}


def compared_model(spec: str) -> tuple[tuple, dict, dict | None, int | None]:
    """One model of an `eval compare` output, from 'PATH#MODEL': ((suite, setting, sorted tasks),
    its pooled row, its per-task seeds (None in outputs written before compare kept them), and its
    episodes per task and run)."""
    path, _, name = spec.rpartition("#")
    f = Path(path) / "compare.json" if Path(path).is_dir() else Path(path)
    if not f.is_file():
        raise CompareError(f"'{spec}': {f} is not a file (expected COMPARE.json#MODEL, an `eval compare` output)")
    c = read_json_object(f, CompareError)
    if not {"suite", "setting", "tasks", "models"} <= set(c) or not isinstance(c["models"], dict):
        raise CompareError(f"{f} is not an `eval compare` output (needs suite, setting, tasks, models)")
    if name not in c["models"]:
        raise CompareError(f"'{spec}': {f} has no model {name!r} (it has: {', '.join(c['models'])})")
    row = c["models"][name]
    need = {"runs", "tasks", "mean_success", "seed_means", "seed_sd", "pooled"}
    if not need <= set(row) or set(row["tasks"]) != set(c["tasks"]):
        raise CompareError(f"{f}: model {name!r} lacks {', '.join(sorted(need - set(row))) or 'per-task rows'}")
    return ((c["suite"], c["setting"], tuple(sorted(c["tasks"]))), row, c.get("task_seeds"),
            c.get("episodes_per_task_per_run"))


def _shared_episodes(loaded: dict, published: dict) -> tuple[str, str, tuple, dict, list[str]]:
    """(suite, setting, tasks, task_seeds, names matched without seeds) of the episodes every model
    met, or CompareError. `loaded`: name -> eval sim runs; `published`: name -> `compared_model`."""
    keys = {_episodes_key(r) for runs in loaded.values() for _, r in runs}
    keys |= {(k[0], k[1], tuple((t, tuple(seeds[t])) for t in sorted(seeds))) for k, _, seeds, _ in published.values()
             if seeds is not None}
    per_run = {len(s) for k in keys for _, s in k[2]} | {n for _, _, seeds, n in published.values() if seeds is None}
    kinds = {(k[0], k[1], tuple(t for t, _ in k[2])) for k in keys} | {k for k, *_ in published.values()}
    if len(keys) > 1 or len(kinds) != 1 or len(per_run) != 1:
        raise CompareError("the evaluations ran different suites, settings, tasks or seeds; re-run them with "
                           "`eval sim --seeds-from ONE/results.json` so every model meets the same episodes")
    (suite, setting, tasks), = kinds
    if not keys:
        raise CompareError("no model records its evaluation seeds; give at least one NAME=GLOB of eval sim outputs")
    task_seeds = {t: list(s) for t, s in next(iter(keys))[2]}
    unverified = [name for name, (_, _, seeds, _) in published.items() if seeds is None]
    for name in unverified:  # no seeds to compare: its pooled episodes must be runs x the seeds per run
        row = published[name][1]
        if any(row["tasks"][t]["episodes"] != len(row["runs"]) * len(task_seeds[t]) for t in tasks):
            raise CompareError(f"model {name!r}: its episodes per task are not {len(row['runs'])} runs x "
                               f"{len(task_seeds[tasks[0]])} seeds, so it did not meet the same episodes")
    return suite, setting, tasks, task_seeds, unverified


def compare(models: list[tuple[str, str]]) -> dict:
    """`models`: (name, GLOB of eval sim outputs) or (name, 'COMPARE.json#MODEL', a model of an
    earlier comparison whose run directories may be gone). Every model must have met the same
    episodes: the same per-task seeds, or, for a compare.json written before compare kept its
    seeds, the same suite, setting, tasks and episodes per task and run (flagged in the output)."""
    if len(models) < 1:
        raise CompareError("give at least one --model NAME=GLOB")
    loaded = {name: load_results(pattern) for name, pattern in models if "#" not in pattern}
    published = {name: compared_model(pattern) for name, pattern in models if "#" in pattern}
    suite, setting, tasks, task_seeds, unverified = _shared_episodes(loaded, published)
    table = {name: pool_runs(loaded[name], tasks) if name in loaded else published[name][1] for name, _ in models}
    first = models[0][0]
    diffs = {}
    for name in list(table)[1:]:
        parts = [newcombe_diff(table[first]["tasks"][t]["successes"], table[first]["tasks"][t]["episodes"],
                               table[name]["tasks"][t]["successes"], table[name]["tasks"][t]["episodes"])
                 for t in tasks]
        d, (lo, hi) = combine_task_differences(parts)
        diffs[f"{first} - {name}"] = {"mean_diff": d, "ci95": [lo, hi], "separated": lo > 0 or hi < 0,
                                      "per_task": {t: {"diff": p[0], "ci95": [p[1], p[2]]} for t, p in zip(tasks, parts)},
                                      "over_seeds": welch_seed_diff(table[first]["seed_means"], table[name]["seed_means"]),
                                      "episodes_to_separate": episodes_to_separate(
                                          [table[first]["tasks"][t]["success"] for t in tasks],
                                          [table[name]["tasks"][t]["success"] for t in tasks])}
    return {"suite": suite, "setting": setting, "tasks": list(tasks),
            "episodes_per_task_per_run": len(task_seeds[tasks[0]]), "task_seeds": task_seeds,
            "seeds_not_recorded": unverified, "models": table, "differences": diffs}


def _cell(v: dict) -> str:
    sd = "" if v["seed_sd"] is None else f" ({v['seed_mean']:.2f} ± {v['seed_sd']:.2f})"
    return f"{v['success']:.2f} [{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}] {v['successes']}/{v['episodes']}{sd}"


def markdown(c: dict) -> str:
    names = list(c["models"])
    lines = [f"### {c['suite']} / {c['setting']}: {', '.join(names)}", "",
             ("Pooled success over all training seeds' episodes, [95% Wilson interval], successes/episodes, "
             "(mean ± sd over training seeds)."), "",
             "| task | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for t in c["tasks"]:
        lines.append(f"| {t} | " + " | ".join(_cell(c["models"][m]["tasks"][t]) for m in names) + " |")
    cells = []
    for m in names:
        v = c["models"][m]
        sd = "" if v["seed_sd"] is None else f" ± {v['seed_sd']:.2f} over {len(v['seed_means'])} seeds"
        p = v["pooled"]
        cells.append(f"**{v['mean_success']:.3f}**{sd}; pooled [{p['ci95'][0]:.2f}, {p['ci95'][1]:.2f}] "
                     f"{p['successes']}/{p['episodes']}")
    lines.append("| **mean over tasks** | " + " | ".join(cells) + " |")
    for pair, d in c["differences"].items():
        verdict = "separated" if d["separated"] else "not separated (interval contains 0)"
        lines += ["", (f"Difference {pair}: {d['mean_diff']:+.3f}, 95% CI [{d['ci95'][0]:+.3f}, {d['ci95'][1]:+.3f}] "
                      f"(Newcombe per task, combined; evaluation noise only): {verdict}.")]
        w = d.get("over_seeds")
        if w is None:
            lines += ["", "Over training seeds: not tested (a model has fewer than 2 seeds)."]
        elif w["ci95"] is None:
            lines += ["", "Over training seeds: not tested (no seed-to-seed spread in either model)."]
        else:
            verdict = "separated" if w["separated"] else "not separated (interval contains 0)"
            lines += ["", (f"Over training seeds ({w['seeds'][0]} and {w['seeds'][1]}): {w['mean_diff']:+.3f}, 95% CI "
                          f"[{w['ci95'][0]:+.3f}, {w['ci95'][1]:+.3f}] (Welch t on the seeds' mean success, "
                          f"{w['df']:.1f} df): {verdict}.")]
        lines += ["", _power_line(d, w)]
    for name in c.get("seeds_not_recorded") or []:
        lines += ["", (f"({name}: from a compare.json written before compare kept its seeds; it is matched on "
                      "suite, setting, tasks and episodes per task and run, not seed by seed.)")]
    return "\n".join(lines) + "\n"


def _power_line(d: dict, w: dict | None) -> str:
    """The planning figures (eval/power.py) of one difference, as one sentence."""
    if abs(d["mean_diff"]) < TIE:
        return "Planning: the two means are equal; no sample size separates them."
    n_ep = d.get("episodes_to_separate")
    parts = [f"about {n_ep:,} evaluation episodes per model" if n_ep else None]
    if w is not None and w.get("ci95") is not None:
        n = w.get("seeds_to_separate")
        parts.append(f"about {n} training seeds per model" if n else f"more than {MAX_SEEDS} training seeds per model")
    parts = [p for p in parts if p]
    if not parts:
        return "Planning: no figure (the difference was written before compare kept its planning figures)."
    return (f"Planning (eval/power.py; the measured difference and spread taken as the truth): {' and '.join(parts)} "
            "would separate this difference at 95%.")


def figure(c: dict):
    """The comparison's bar chart: per-task and mean success with Wilson intervals, and, where a
    model has several training seeds, each seed's mean success as a dot on its mean bar (the
    interval sees evaluation noise only; the dots show the seed spread it leaves out)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    names, tasks = list(c["models"]), c["tasks"] + ["mean"]
    x = np.arange(len(tasks))
    w = 0.8 / len(names)
    fig, ax = plt.subplots(figsize=(1.4 * len(tasks) + 2, 3.6))
    dot_label = "one training seed's mean"  # in the legend once, on the first model with dots
    for i, m in enumerate(names):
        rows = c["models"][m]["tasks"]
        vals = [rows[t]["success"] for t in c["tasks"]] + [c["models"][m]["mean_success"]]
        lo = [rows[t]["ci95"][0] for t in c["tasks"]] + [c["models"][m]["pooled"]["ci95"][0]]
        hi = [rows[t]["ci95"][1] for t in c["tasks"]] + [c["models"][m]["pooled"]["ci95"][1]]
        err = np.clip([np.subtract(vals, lo), np.subtract(hi, vals)], 0, None)
        at = x + (i - (len(names) - 1) / 2) * w
        ax.bar(at, vals, w, yerr=err, capsize=3, label=m)
        seeds = c["models"][m]["seed_means"]
        if len(seeds) > 1:
            ax.scatter([at[-1]] * len(seeds), seeds, s=14, color="black", zorder=3, label=dot_label)
            dot_label = None
    ax.set_xticks(x, tasks, rotation=20, ha="right")
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success (95% Wilson)")
    ax.set_title(f"{c['suite']} / {c['setting']}")
    ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0), fontsize=8)  # outside: never over a bar
    fig.tight_layout()
    return fig


def plot(c: dict, path: Path) -> None:
    import matplotlib.pyplot as plt

    fig = figure(c)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def labelled_arg(flag: str, form: str, example: str):
    """An argparse type for `LABEL=VALUE` options (`--model NAME=GLOB`, `--cell LABEL=PATH`)."""

    def parse(s: str) -> tuple[str, str]:
        label, sep, value = s.partition("=")
        if not sep or not label or not value:
            raise argparse.ArgumentTypeError(f"{flag} {s!r}: expected {form} (e.g. {example})")
        return label, value

    return parse


_model_arg = labelled_arg("--model", "NAME=GLOB or NAME=COMPARE.json#MODEL", "futureduet='runs/fd_s*/eval'")


def add_parser(sub) -> None:
    s = sub.add_parser("compare", help="models side by side from their eval sim results, with intervals")
    s.add_argument("--model", action="append", type=_model_arg, required=True, metavar="NAME=GLOB",
                   help="a model and its eval sim output directories (one per training seed), or one model "
                        "of an earlier compare output (COMPARE.json#MODEL); repeat; differences are taken "
                        "against the first")
    s.add_argument("--out", required=True, help="output directory (compare.json, compare.md, compare.png)")


def write_outputs(out: str | Path, stem: str, result: dict, to_markdown, to_plot) -> None:
    """OUT/STEM.json, OUT/STEM.md and OUT/STEM.png of one result; the table also to stdout."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.json").write_text(json.dumps(result, indent=2))
    text = to_markdown(result)
    (out / f"{stem}.md").write_text(text)
    to_plot(result, out / f"{stem}.png")
    print(text)
    print(f"wrote {out}/{stem}.json, {stem}.md, {stem}.png")


def run_command(command: str, build, out: str | Path, to_markdown, to_plot) -> int:
    """The body of `eval compare` / `curve` / `summary`: build the result, or print why not (exit 2);
    then write OUT/COMMAND.{json,md,png}."""
    try:
        result = build()
    except CompareError as e:
        print(f"futureduet eval {command}: error: {e}", file=sys.stderr)
        return 2
    write_outputs(out, command, result, to_markdown, to_plot)
    return 0


def run(args) -> int:
    return run_command("compare", lambda: compare(args.model), args.out, markdown, plot)
