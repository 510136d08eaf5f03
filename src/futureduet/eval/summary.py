"""`futureduet eval summary`: one pair of models over many comparisons, as one table and one plot.

    futureduet eval summary --cell "mw10 clean"=docs/results/mw10_clean \
        --cell "mw10 randomized"=docs/results/mw10_randomized_3seeds --out SUMMARY

Each `--cell LABEL=PATH` is one `eval compare` output (its directory or its compare.json), e.g.
one suite and setting. Every cell must hold the same two models (the first `--model` of each
comparison and the one it is compared against), so the table reads as "does model A beat model B,
cell by cell". Nothing is recomputed: the rates, Wilson intervals and Newcombe differences are
those of each compare.json, so a cell here always agrees with its own section.

Writes SUMMARY/summary.json, SUMMARY/summary.md and SUMMARY/summary.png (a forest plot: each
cell's difference with its 95% interval, the zero line, separated cells filled, and under it in
grey the interval over training seeds).

The "over seeds" column is Welch's t interval on the training seeds' mean successes
(`compare.welch_seed_diff`), taken from compare.json's `over_seeds`; a compare.json written before
compare kept it (or its `seeds_to_separate` planning figure, eval/power.py) gets it from its own
`seed_means`, the same numbers.
"""

from __future__ import annotations

from pathlib import Path

from futureduet.eval.compare import CompareError, labelled_arg, run_command, welch_seed_diff
from futureduet.eval.power import MAX_SEEDS, TIE
from futureduet.json_files import read_json_object


def _load(label: str, path: str) -> dict:
    f = Path(path) / "compare.json" if Path(path).is_dir() else Path(path)
    if not f.is_file():
        raise CompareError(f"--cell {label}: {path} holds no compare.json (an `eval compare --out` directory)")
    c = read_json_object(f, lambda m: CompareError(f"--cell {label}: {m}"))
    if not {"suite", "setting", "models", "differences"} <= set(c):
        raise CompareError(f"--cell {label}: {f} is not an `eval compare` compare.json")
    if len(c["differences"]) != 1:
        raise CompareError(f"--cell {label}: {f} compares {len(c['models'])} models; a summary cell needs "
                           "exactly two (re-run `eval compare` with the two models)")
    return c


def summarize(cells: list[tuple[str, str]]) -> dict:
    if not cells:
        raise CompareError("give at least one --cell LABEL=PATH")
    if len({label for label, _ in cells}) != len(cells):
        raise CompareError("two --cell arguments share one label")
    loaded = [(label, _load(label, path)) for label, path in cells]
    pairs = {next(iter(c["differences"])) for _, c in loaded}
    if len(pairs) != 1:
        raise CompareError(f"the cells compare different model pairs ({', '.join(sorted(pairs))}); "
                           "name the models the same way in every `eval compare`")
    pair = pairs.pop()
    a, b = list(loaded[0][1]["models"])
    rows = []
    for label, c in loaded:
        d = c["differences"][pair]
        models = {}
        for m in (a, b):
            v = c["models"][m]
            models[m] = {"mean_success": v["mean_success"], "seed_sd": v["seed_sd"],
                         "seeds": len(v["seed_means"]), **v["pooled"]}
        seeds = d.get("over_seeds")
        older = "over_seeds" not in d or (seeds is not None and "seeds_to_separate" not in seeds)
        if older:  # a compare.json from before compare kept these: the same numbers from its seed means
            seeds = welch_seed_diff(c["models"][a]["seed_means"], c["models"][b]["seed_means"])
        rows.append({"cell": label, "suite": c["suite"], "setting": c["setting"], "tasks": len(c["tasks"]),
                     "models": models, "mean_diff": d["mean_diff"], "ci95": d["ci95"], "separated": d["separated"],
                     "over_seeds": seeds})
    return {"pair": pair, "models": [a, b], "cells": rows}


def _signed(x: float) -> str:
    return f"{round(x, 3) + 0.0:+.3f}"  # + 0.0: a difference of -1e-17 prints as +0.000, not -0.000


def _model(v: dict) -> str:
    sd = "" if v["seed_sd"] is None else f" ± {v['seed_sd']:.2f}"
    return (f"{v['mean_success']:.3f}{sd} [{v['ci95'][0]:.2f}, {v['ci95'][1]:.2f}] "
            f"{v['successes']}/{v['episodes']}")


def _over_seeds(w: dict | None) -> str:
    if w is None or w["ci95"] is None:
        return "-"
    return f"{_signed(w['mean_diff'])} [{_signed(w['ci95'][0])}, {_signed(w['ci95'][1])}] {'yes' if w['separated'] else 'no'}"


def _seeds_to_separate(w: dict | None) -> str:
    if w is None or w["ci95"] is None:
        return "-"
    if abs(w["mean_diff"]) < TIE:
        return "none (a tie)"
    return f"> {MAX_SEEDS}" if w["seeds_to_separate"] is None else str(w["seeds_to_separate"])


def markdown(s: dict) -> str:
    a, b = s["models"]
    lines = [f"### {s['pair']}, every comparison", "",
             ("Seeds: training seeds per model (A/B in the models' column order where they differ). "
              "Mean success over tasks ± sd over training seeds, [pooled 95% Wilson interval], "
              "successes/episodes; difference of mean success with its 95% interval (Newcombe per task, "
              "combined; evaluation noise only), from each cell's compare.json; over seeds: Welch's t "
              "interval on the training seeds' mean successes (seed spread included; - with fewer than 2 "
              "seeds per model); seeds to separate: the training seeds per model at which the measured "
              "difference and seed spread would separate over seeds (eval/power.py; a planning figure, "
              "not a result)."), "",
             (f"| cell | tasks | seeds | {a} | {b} | difference [95% CI] | separated | over seeds [95% CI] "
              "| seeds to separate |"),
             "|---|---:|---:|---:|---:|---:|---|---|---:|"]
    for r in s["cells"]:
        na, nb = r["models"][a]["seeds"], r["models"][b]["seeds"]  # per model, in column order where they differ
        lines.append(f"| {r['cell']} | {r['tasks']} | {na if na == nb else f'{na}/{nb}'} | "
                     f"{_model(r['models'][a])} | {_model(r['models'][b])} | "
                     f"{_signed(r['mean_diff'])} [{_signed(r['ci95'][0])}, {_signed(r['ci95'][1])}] | "
                     f"{'yes' if r['separated'] else 'no'} | {_over_seeds(r.get('over_seeds'))} | "
                     f"{_seeds_to_separate(r.get('over_seeds'))} |")
    wins = sum(r["separated"] and r["mean_diff"] > 0 for r in s["cells"])
    losses = sum(r["separated"] and r["mean_diff"] < 0 for r in s["cells"])
    lines += ["", (f"{a} is separated above {b} in {wins} of {len(s['cells'])} cells and below it in {losses}; "
                   f"the other {len(s['cells']) - wins - losses} are not separated.")]
    tested = [r["over_seeds"] for r in s["cells"] if r.get("over_seeds") and r["over_seeds"]["ci95"]]
    up = sum(w["separated"] and w["mean_diff"] > 0 for w in tested)
    down = sum(w["separated"] and w["mean_diff"] < 0 for w in tested)
    lines += ["", (f"Over training seeds (Welch t, {len(tested)} cells with >= 2 seeds per model): {a} is separated "
                   f"above {b} in {up} and below it in {down}.")]
    return "\n".join(lines) + "\n"


def plot(s: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = s["cells"]
    fig, ax = plt.subplots(figsize=(9.0, 0.55 * len(rows) + 1.6))
    for i, r in enumerate(rows):
        y = len(rows) - 1 - i
        w = r.get("over_seeds")
        if w and w["ci95"]:  # the wider interval over training seeds, drawn under the episodes' one
            ax.plot(w["ci95"], [y - 0.18, y - 0.18], color="tab:grey", lw=1)
        lo, hi = r["ci95"]
        ax.plot([lo, hi], [y, y], color="tab:blue", lw=2)
        ax.plot([r["mean_diff"]], [y], "o", color="tab:blue", mfc="tab:blue" if r["separated"] else "white", ms=7)
    ax.axvline(0, color="grey", lw=1, ls="--")
    ax.set_yticks(range(len(rows)), [r["cell"] for r in reversed(rows)])
    ax.set_xlabel(f"{s['pair']}: difference of mean success\nblue: 95% CI over episodes (filled: separated from 0)\n"
                  "grey: 95% CI over training seeds (Welch t)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


_cell_arg = labelled_arg("--cell", "LABEL=PATH", "\"mw10 clean\"=docs/results/mw10_clean, an `eval compare --out` directory")


def add_parser(sub) -> None:
    s = sub.add_parser("summary", help="one pair of models over many `eval compare` outputs: table and forest plot")
    s.add_argument("--cell", action="append", type=_cell_arg, required=True, metavar="LABEL=PATH",
                   help="one comparison (an `eval compare --out` directory or its compare.json); repeat")
    s.add_argument("--out", required=True, help="output directory (summary.json, summary.md, summary.png)")


def run(args) -> int:
    return run_command("summary", lambda: summarize(args.cell), args.out, markdown, plot)
