"""Study tables and figure: per arm, success per task and overall (mean ± sd over seeds), with a
95% interval of the overall success over all evaluation episodes (Wilson score interval on the
pooled episodes: it covers evaluation noise, not seed-to-seed variance, which the sd shows)."""

from __future__ import annotations

import statistics
from pathlib import Path

from futureduet.eval.stats import wilson_interval


def _ms(values: list[float]) -> dict:
    if not values:
        return {"mean": None, "std": None, "n": 0}
    return {"mean": statistics.fmean(values), "std": statistics.stdev(values) if len(values) > 1 else 0.0,
            "n": len(values)}


def summarize_runs(runs: list[dict], arms: list[str], tasks: list[str], episodes_per_task: int | None = None) -> dict:
    out = {}
    for arm in arms:
        rs = [r for r in runs if r["arm"] == arm]
        if not rs:
            continue
        per_run = [len(r["tasks"]) * r.get("episodes_per_task", episodes_per_task or 0) for r in rs]
        n = sum(per_run)
        # Pooled successes: each run's mean success times its episodes (whole counts by design).
        k = round(sum(r["mean_success"] * m for r, m in zip(rs, per_run)))
        overall = _ms([r["mean_success"] for r in rs])
        out[arm] = {
            "overall": overall, "episodes": n, "ci95": list(wilson_interval(k, n)) if n else None,
            "tasks": {t: _ms([r["tasks"][t] for r in rs if t in r["tasks"]]) for t in tasks},
            "infer_ms": statistics.median(r["infer_ms"] for r in rs),
            "deployed_params": rs[0]["deployed_params"],
        }
    return out


def _fmt(s: dict) -> str:
    if not s["n"]:
        return "-"
    return f"{100 * s['mean']:.1f}" + (f" ± {100 * s['std']:.1f}" if s["n"] > 1 else "")


def markdown(result: dict) -> str:
    plan, summ = result["plan"], result["summary"]
    tasks = plan["tasks"]
    setup = (f"Preset `{plan['preset']}`, {plan['train_steps']} training steps, training seeds {plan['seeds']}, "
             f"{plan['eval_episodes_per_task']} evaluation episodes per task on seeds {plan['eval_seeds'][0]}-"
             f"{plan['eval_seeds'][1]} (the same for every arm). Success rate in % (mean ± sd over seeds).")
    lines = [f"# Study `{plan['study']}` on `{plan['suite']}` ({plan['setting']})", "", plan["description"], "",
             setup, "",
             "| arm | " + " | ".join(tasks) + " | overall | 95% interval (episodes) | seeds | deployed params | infer ms |",
             "|---|" + "---:|" * (len(tasks) + 5)]
    desc = {a["name"]: a["description"] for a in plan["arms"]}
    for arm, s in summ.items():
        lines.append(f"| `{arm}` | " + " | ".join(_fmt(s["tasks"][t]) for t in tasks)
                     + f" | **{_fmt(s['overall'])}** | {_ci(s)} | {s['overall']['n']}"
                     + f" | {s['deployed_params'] / 1e6:.2f} M"
                     + f" | {s['infer_ms']:.0f} |")
    lines += ["", "Arms:", ""] + [f"- `{k}`: {v}" for k, v in desc.items()]
    if plan.get("merged_from"):
        lines += ["", "Merged from: " + ", ".join(f"`{w}`" for w in plan["merged_from"]) + "."]
    note = ("infer ms: median CPU latency of one `Policy.infer` (batch 1, one thread) on this machine; "
            "use `futureduet bench latency` for the benchmark.")
    lines += ["", note, ""]
    return "\n".join(lines)


def _ci(s: dict) -> str:
    if not s.get("ci95"):
        return "-"
    lo, hi = s["ci95"]
    return f"{100 * lo:.0f}-{100 * hi:.0f} (n={s['episodes']})"


def _require_study(result: dict, where: str) -> None:
    for key in ("plan", "runs"):
        if key not in result:
            raise ValueError(f"{where}: not a study.json (no '{key}')")


def regenerate(result: dict, where: str = "study.json") -> str:
    """The study's table recomputed from its runs (a committed study.json is enough)."""
    _require_study(result, where)
    plan = result["plan"]
    arms = [a["name"] for a in plan["arms"]]
    summary = summarize_runs(result["runs"], arms, plan["tasks"], plan.get("eval_episodes_per_task"))
    return markdown({"plan": plan, "runs": result["runs"], "summary": summary})


# Plan fields that decide what a run's numbers mean: study.json files merge only where they agree.
_MUST_AGREE = ("study", "suite", "setting", "tasks", "preset", "train_steps", "batch_size",
               "eval_episodes_per_task", "eval_seeds")
# Per-invocation fields (speed switches, the cost model, the budget): dropped from a merged plan.
_PER_RUN = ("compile_eval", "eval_batch", "parallel", "estimate_hours", "cost_model", "budget", "trainings", "teacher")


def merge(results: list[tuple[dict, str]]) -> dict:
    """One study.json from several runs of the same study (other arms or seeds, other directories).

    Refuses files whose setup differs (any of `_MUST_AGREE`), an arm whose model differs between
    files (its cache fingerprint covers the model config and the teacher path), and an (arm, seed)
    that two files report with different numbers; the same (arm, seed) reported twice identically
    (a resumed job) is kept once."""
    from futureduet.studies.specs import get_study

    if not results:
        raise ValueError("nothing to merge")
    for result, where in results:
        _require_study(result, where)
    first, first_where = results[0]
    base = first["plan"]
    arms: dict[str, dict] = {}
    runs: dict[tuple[str, int], tuple[dict, str]] = {}
    for result, where in results:
        plan = result["plan"]
        for key in _MUST_AGREE:
            if plan.get(key) != base.get(key):
                raise ValueError(f"cannot merge {where} with {first_where}: '{key}' differs "
                                 f"({plan.get(key)!r} against {base.get(key)!r})")
        if plan.get("data") and base.get("data") and plan["data"] != base["data"]:  # older files lack it
            raise ValueError(f"cannot merge {where} with {first_where}: trained on other demos "
                             f"({plan['data']} against {base['data']})")
        for a in plan["arms"]:
            seen = arms.setdefault(a["name"], a)
            if seen.get("cache") != a.get("cache"):
                raise ValueError(f"cannot merge {where}: arm '{a['name']}' is another model there "
                                 f"(cache {a.get('cache')} against {seen.get('cache')})")
        for r in result["runs"]:
            k = (r["arm"], r["seed"])
            if k in runs:
                old, old_where = runs[k]
                same = all(old.get(f) == r.get(f) for f in ("mean_success", "tasks", "episodes_per_task"))
                if not same:
                    raise ValueError(f"arm '{k[0]}' seed {k[1]} has different results in {old_where} and {where}")
                continue
            runs[k] = (r, where)
    spec_order = {a.name: i for i, a in enumerate(get_study(base["study"]).arms)}
    names = sorted(arms, key=lambda n: (spec_order.get(n, len(spec_order)), n))
    plan = {k: v for k, v in base.items() if k not in _PER_RUN}
    plan.update(arms=[arms[n] for n in names], seeds=sorted({s for _, s in runs}),
                merged_from=[w for r, where in results for w in (r["plan"].get("merged_from") or [where])])
    rows = [runs[k][0] for k in sorted(runs, key=lambda k: (names.index(k[0]), k[1]))]
    summary = summarize_runs(rows, names, plan["tasks"], plan.get("eval_episodes_per_task"))
    return {"plan": plan, "runs": rows, "summary": summary}


def write_report(result: dict, root: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (root / "study.md").write_text(markdown(result))
    summ = result["summary"]
    if not summ:
        return
    arms = list(summ)
    fig, ax = plt.subplots(figsize=(1.2 * len(arms) + 2, 3.5))
    means = [100 * (summ[a]["overall"]["mean"] or 0) for a in arms]
    # Error bars: the pooled 95% Wilson interval (it exists for one seed too; the sd does not).
    cis = [summ[a].get("ci95") or [summ[a]["overall"]["mean"] or 0] * 2 for a in arms]
    errs = [[max(m - 100 * lo, 0) for m, (lo, _) in zip(means, cis)],
            [max(100 * hi - m, 0) for m, (_, hi) in zip(means, cis)]]
    ax.bar(range(len(arms)), means, yerr=errs, capsize=3, color=[f"C{i}" for i in range(len(arms))])
    for i, a in enumerate(arms):
        n = summ[a]["overall"]["n"]
        ax.text(i, 2, f"{n} seed{'s' * (n != 1)}", ha="center", fontsize=7, color="white")
    ax.set_xticks(range(len(arms)), arms, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success (%), 95% interval")
    ax.set_ylim(0, 100)
    plan = result["plan"]
    ax.set_title(f"{plan['study']} study on {plan['suite']} ({plan.get('setting', '')})", fontsize=10)
    fig.tight_layout()
    fig.savefig(root / "study.png", dpi=120)
    plt.close(fig)
