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
             "| arm | " + " | ".join(tasks) + " | overall | 95% interval (episodes) | deployed params | infer ms |",
             "|---|" + "---:|" * (len(tasks) + 4)]
    desc = {a["name"]: a["description"] for a in plan["arms"]}
    for arm, s in summ.items():
        lines.append(f"| `{arm}` | " + " | ".join(_fmt(s["tasks"][t]) for t in tasks)
                     + f" | **{_fmt(s['overall'])}** | {_ci(s)} | {s['deployed_params'] / 1e6:.2f} M"
                     + f" | {s['infer_ms']:.0f} |")
    lines += ["", "Arms:", ""] + [f"- `{k}`: {v}" for k, v in desc.items()]
    note = ("infer ms: median CPU latency of one `Policy.infer` (batch 1, one thread) on this machine; "
            "use `futureduet bench latency` for the benchmark.")
    lines += ["", note, ""]
    return "\n".join(lines)


def _ci(s: dict) -> str:
    if not s.get("ci95"):
        return "-"
    lo, hi = s["ci95"]
    return f"{100 * lo:.0f}-{100 * hi:.0f} (n={s['episodes']})"


def regenerate(result: dict, where: str = "study.json") -> str:
    """The study's table recomputed from its runs (a committed study.json is enough)."""
    for key in ("plan", "runs"):
        if key not in result:
            raise ValueError(f"{where}: not a study.json (no '{key}')")
    plan = result["plan"]
    arms = [a["name"] for a in plan["arms"]]
    summary = summarize_runs(result["runs"], arms, plan["tasks"], plan.get("eval_episodes_per_task"))
    return markdown({"plan": plan, "runs": result["runs"], "summary": summary})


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
    errs = [100 * (summ[a]["overall"]["std"] or 0) for a in arms]
    ax.bar(range(len(arms)), means, yerr=errs, capsize=3, color=[f"C{i}" for i in range(len(arms))])
    ax.set_xticks(range(len(arms)), arms, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success (%)")
    ax.set_ylim(0, 100)
    ax.set_title(f"{result['plan']['study']} study on {result['plan']['suite']}", fontsize=10)
    fig.tight_layout()
    fig.savefig(root / "study.png", dpi=120)
    plt.close(fig)
