"""Study tables and figure: per arm, success per task and overall (mean ± sd over seeds), with a
95% interval of the overall success over all evaluation episodes (Wilson score interval on the
pooled episodes: it covers evaluation noise, not seed-to-seed variance, which the sd shows), the
paper's number beside it, and each ordering the paper claims measured as a difference with its
interval (Newcombe per task, combined, as `futureduet eval compare`)."""

from __future__ import annotations

import statistics
from pathlib import Path

from futureduet.eval.power import MAX_SEEDS, TIE, seeds_to_separate_paired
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


def _task_counts(runs: list[dict], arm: str, tasks: list[str], episodes_per_task: int | None) -> dict:
    """(successes, episodes) per task over all of an arm's runs."""
    rs = [r for r in runs if r["arm"] == arm]
    out = {}
    for t in tasks:
        have = [r for r in rs if t in r["tasks"]]
        n = [r.get("episodes_per_task", episodes_per_task or 0) for r in have]
        # A run stores success fractions of whole episode counts, so rounding recovers the count.
        out[t] = (sum(round(r["tasks"][t] * m) for r, m in zip(have, n)), sum(n))
    return out


def paper_orderings(plan: dict, runs: list[dict]) -> list[dict]:
    """Each ordering the paper claims for this study, (lower, higher), measured on the training
    seeds both arms ran: the difference of mean success over tasks (higher - lower) with its 95%
    interval, the paper's difference, and a verdict. Episodes pool over those seeds, so the interval
    is evaluation noise; seed-to-seed spread is in the table's sd."""
    from futureduet.studies.specs import get_study

    spec = get_study(plan["study"])
    out = []
    for lo_arm, hi_arm in spec.orderings:
        c = _contrast(spec, plan, runs, (lo_arm,), (hi_arm,))
        if c is not None:
            out.append({"lower": lo_arm, "higher": hi_arm, **c})
    return out


def main_effects(plan: dict, runs: list[dict]) -> list[dict]:
    """Each main effect of the study's factorial design (`StudySpec.effects`): mean success of the
    arms with the factor minus the arms without it, measured as one ordering whose sides are
    groups of arms (`_contrast`). Pooling arms with different success rates makes the binomial
    interval conservative; as everywhere here it covers evaluation noise, not seed-to-seed spread,
    which the per-seed differences and, from 3 seeds on, their t interval show."""
    from futureduet.studies.specs import get_study

    spec = get_study(plan["study"])
    out = []
    for label, lower, higher in spec.effects:
        c = _contrast(spec, plan, runs, lower, higher)
        if c is not None:
            out.append({"effect": label, "lower": list(lower), "higher": list(higher), **c,
                        "ci95_over_seeds": _t_interval(c["per_seed"])})
    return out


def _contrast(spec, plan: dict, runs: list[dict], lower: tuple[str, ...], higher: tuple[str, ...]) -> dict | None:
    """Mean success of the `higher` arms minus the `lower` arms, on the training seeds every one of
    them ran (so both sides hold the same seeds of each arm: balanced). Per task, each side's
    episodes are pooled over its arms and seeds; Newcombe per task, combined (as `eval compare`).
    None where no seed or task is shared."""
    from futureduet.eval.compare import combine_task_differences, newcombe_diff

    tasks, per_task = plan["tasks"], plan.get("eval_episodes_per_task")
    seed_sets = [{r["seed"] for r in runs if r["arm"] == a} for a in (*lower, *higher)]
    seeds = sorted(set.intersection(*seed_sets))
    if not seeds:
        return None
    matched = [r for r in runs if r["seed"] in seeds]
    sides = []
    for side in (higher, lower):
        counts = [_task_counts(matched, a, tasks, per_task) for a in side]
        sides.append({t: (sum(c[t][0] for c in counts), sum(c[t][1] for c in counts)) for t in tasks})
    parts = [newcombe_diff(*sides[0][t], *sides[1][t]) for t in tasks if sides[0][t][1] and sides[1][t][1]]
    if not parts:
        return None
    d, ci = combine_task_differences(parts)
    d = 0.0 if abs(d) < TIE else d  # equal counts can sum to ~1e-18 in floating point: a tie, not a sign
    papers = [[spec.arm(a).paper for a in side] for side in (higher, lower)]
    paper = (statistics.fmean(papers[0]) - statistics.fmean(papers[1])
             if all(p is not None for side in papers for p in side) else None)
    # Per training seed: does the sign hold in each seed, or does one seed carry the mean?
    success = {(r["arm"], r["seed"]): r["mean_success"] for r in matched}
    per_seed = [statistics.fmean(success[a, s] for a in higher) - statistics.fmean(success[a, s] for a in lower)
                for s in seeds]
    # Planning figure (eval/power.py): the seeds at which these per-seed differences would separate.
    to_separate = (seeds_to_separate_paired(statistics.fmean(per_seed), statistics.stdev(per_seed))
                   if len(per_seed) >= 2 else None)
    return {"diff": d, "ci95": list(ci), "paper_diff": paper, "verdict": _verdict(d, ci), "seeds": seeds,
            "per_seed": per_seed, "seeds_to_separate": to_separate,
            "episodes": [sum(n for _, n in side.values()) for side in (sides[1], sides[0])]}


def _verdict(d: float, ci) -> str:
    if ci[0] > 0:
        return "reproduces (separated)"
    if ci[1] < 0:
        return "reversed (separated)"
    return "same direction, not separated" if d > 0 else "reversed, not separated" if d < 0 else "no difference"


def _t_interval(values: list[float]) -> list[float] | None:
    """95% Student-t interval of the mean over training seeds (each seed one independent training
    of every arm): it covers seed-to-seed spread, which the episode interval does not. None below
    3 seeds (with 2, t = 12.7 makes it uninformative)."""
    if len(values) < 3:
        return None
    from scipy.stats import t

    m, half = statistics.fmean(values), t.ppf(0.975, len(values) - 1) * statistics.stdev(values) / len(values) ** 0.5
    return [m - half, m + half]


def _effects_markdown(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    lines = ["", ("Main effects of the factorial design, each pooled over the other factors (arms with minus "
             "arms without, points; training seeds every arm of the effect ran; per task, each side's episodes "
             "pooled over its arms and seeds, Newcombe, combined):"), "",
             ("| effect | ours, points [95% CI] | paper, points | episodes (without / with) | training seeds "
             "| per seed | over seeds, t 95% CI | verdict | seeds to separate |"),
             "|---|---:|---:|---:|---|---|---:|---|---:|"]
    for r in rows:
        paper = "-" if r["paper_diff"] is None else f"{r['paper_diff']:+.1f}"
        over = r.get("ci95_over_seeds")
        over = "-" if over is None else f"[{100 * over[0]:+.1f}, {100 * over[1]:+.1f}]"
        lines.append(f"| {r['effect']} | {100 * r['diff']:+.1f} [{100 * r['ci95'][0]:+.1f}, {100 * r['ci95'][1]:+.1f}] "
                     f"| {paper} | {r['episodes'][0]} / {r['episodes'][1]} | {', '.join(map(str, r['seeds']))} | "
                     + " / ".join(f"{100 * x:+.1f}" for x in r["per_seed"]) + f" | {over} | {r['verdict']} "
                     f"| {_seeds_to_separate(r)} |")
    lines += ["", ("(The verdict reads the episode interval. The t interval over training seeds, from 3 seeds on, "
              "also covers seed-to-seed spread: where it contains 0, the effect is not shown to survive a new "
              "training seed.)"), "", SEEDS_TO_SEPARATE_NOTE]
    return lines


def _orderings_markdown(plan: dict, rows: list[dict]) -> list[str]:
    if not rows:
        return []
    from futureduet.studies.specs import get_study

    src = get_study(plan["study"]).paper_source
    intro = (f"The paper's orderings ({src}), measured: higher arm minus lower arm, mean success over tasks, "
             "on the training seeds both arms ran, 95% interval (Newcombe per task, combined; episodes pooled "
             "over those seeds: evaluation noise, not seed-to-seed spread).")
    lines = ["", intro, "",
             ("| paper claims | ours, points [95% CI] | paper, points | training seeds (both arms) | per seed | verdict "
              "| seeds to separate |"),
             "|---|---:|---:|---|---|---|---:|"]
    for r in rows:
        paper = "-" if r["paper_diff"] is None else f"{r['paper_diff']:+.1f}"
        lines.append(f"| `{r['lower']}` < `{r['higher']}` | {100 * r['diff']:+.1f} "
                     f"[{100 * r['ci95'][0]:+.1f}, {100 * r['ci95'][1]:+.1f}] | {paper} | "
                     f"{', '.join(map(str, r['seeds']))} | "
                     + " / ".join(f"{100 * x:+.1f}" for x in r.get("per_seed", [])) + f" | {r['verdict']} "
                     f"| {_seeds_to_separate(r)} |")
    lines += ["", SEEDS_TO_SEPARATE_NOTE]
    return lines


SEEDS_TO_SEPARATE_NOTE = ("(Seeds to separate: the training seeds per arm at which the per-seed differences' t "
                          "interval would exclude 0 in the measured direction, taking their measured mean and sd as "
                          "the truth, eval/power.py: a planning figure for the next run, not a result; at or below "
                          "the seeds run, the per-seed differences already separate over seeds.)")


def _seeds_to_separate(r: dict) -> str:
    if len(r.get("per_seed", [])) < 2 or r["diff"] == 0:
        return "-"
    n = r.get("seeds_to_separate")
    return f"> {MAX_SEEDS}" if n is None else str(n)


def _fmt(s: dict) -> str:
    if not s["n"]:
        return "-"
    return f"{100 * s['mean']:.1f}" + (f" ± {100 * s['std']:.1f}" if s["n"] > 1 else "")


def markdown(result: dict) -> str:
    plan, summ = result["plan"], result["summary"]
    tasks = plan["tasks"]
    extra = f" with `{' '.join(plan['model_overrides'])}`" if plan.get("model_overrides") else ""
    setup = (f"Preset `{plan['preset']}`{extra}, {plan['train_steps']} training steps, training seeds {plan['seeds']}, "
             f"{plan['eval_episodes_per_task']} evaluation episodes per task on seeds {plan['eval_seeds'][0]}-"
             f"{plan['eval_seeds'][1]} (the same for every arm). Success rate in % (mean ± sd over seeds).")
    lines = [f"# Study `{plan['study']}` on `{plan['suite']}` ({plan['setting']})", "", plan["description"], "",
             setup, "",
             "| arm | " + " | ".join(tasks) + " | overall | 95% interval (episodes) | seeds | paper | deployed params"
             " | infer ms |",
             "|---|" + "---:|" * (len(tasks) + 6)]
    desc = {a["name"]: a["description"] for a in plan["arms"]}
    paper = _paper_numbers(plan["study"])
    for arm, s in summ.items():
        lines.append(f"| `{arm}` | " + " | ".join(_fmt(s["tasks"][t]) for t in tasks)
                     + f" | **{_fmt(s['overall'])}** | {_ci(s)} | {s['overall']['n']}"
                     + f" | {paper.get(arm, '-')}"
                     + f" | {s['deployed_params'] / 1e6:.2f} M"
                     + f" | {s['infer_ms']:.0f} |")
    lines += _orderings_markdown(plan, result.get("orderings") or paper_orderings(plan, result["runs"]))
    lines += _effects_markdown(result["effects"] if "effects" in result else main_effects(plan, result["runs"]))
    lines += ["", "Arms:", ""] + [f"- `{k}`: {v}" for k, v in desc.items()]
    for key, label in (("renamed_arms", "Runs of another study's arm with the same switches"),
                       ("dropped_arms", "Left out (no arm of this study has their switches)")):
        if plan.get(key):
            lines += ["", f"{label}: " + ", ".join(f"`{w}`" for w in plan[key]) + "."]
    if plan.get("merged_from"):
        lines += ["", "Merged from: " + ", ".join(f"`{w}`" for w in plan["merged_from"]) + "."]
    cost = cpu_time(result["runs"])
    if cost["runs"]:
        lines += ["", f"CPU time of {cost['runs']} arm-seed(s): {cost['hours']:.1f} h "
                  f"(training {cost['train_h']:.1f} h, evaluation {cost['eval_h']:.1f} h; summed step and episode "
                  "times, one core each)" + (f"; {cost['unknown']} run(s) recorded no such times" if cost["unknown"] else "")
                  + "."]
    note = ("infer ms: median CPU latency of one `Policy.infer` (batch 1, one thread) on this machine; "
            "use `futureduet bench latency` for the benchmark.")
    lines += ["", note, ""]
    return "\n".join(lines)


def cpu_time(runs: list[dict]) -> dict:
    """What the runs cost, from their `train_s` / `eval_s` (runs made before they were recorded
    are counted as unknown, not as zero)."""
    known = [r for r in runs if "train_s" in r and "eval_s" in r]
    train, ev = sum(r["train_s"] for r in known) / 3600, sum(r["eval_s"] for r in known) / 3600
    return {"runs": len(known), "unknown": len(runs) - len(known), "train_h": train, "eval_h": ev, "hours": train + ev}


def _paper_numbers(study: str) -> dict:
    from futureduet.studies.specs import get_study

    spec = get_study(study)
    return {a.name: f"{a.paper:.1f} ({spec.paper_source})" for a in spec.arms if a.paper is not None}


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
_MUST_AGREE = ("suite", "setting", "tasks", "preset", "model_overrides", "train_steps", "batch_size",
               "eval_episodes_per_task", "eval_seeds")


def _switches(arm: dict) -> tuple:
    return (arm["pathway"], arm["wrist_target"], tuple(arm["main_targets"]), arm.get("wrist_encoder", "online"))


def _into_study(result: dict, study: str) -> tuple[dict, list[str], list[str]]:
    """A study.json of another study, as runs of `study`: each arm whose switches equal an arm of
    `study` (the same model: e.g. the wrist study's `separate-latent` is the factorial's
    `separate-rgb`) is renamed to it; the others are dropped. Returns (result, renamed, dropped)."""
    from futureduet.studies.specs import get_study

    spec, theirs = get_study(study), result["plan"]["study"]
    names, arms, renamed, dropped = {}, [], [], []
    for a in result["plan"]["arms"]:
        mine = spec.arm_with_switches(_switches(a))
        if mine is None:
            dropped.append(f"{theirs}:{a['name']}")
            continue
        names[a["name"]] = mine.name
        arms.append({**a, "name": mine.name, "description": mine.description})
        renamed.append(f"{theirs}:{a['name']} = {mine.name}")
    runs = [{**r, "arm": names[r["arm"]]} for r in result["runs"] if r["arm"] in names]
    plan = {**result["plan"], "study": study, "description": spec.description, "arms": arms}
    return {**result, "plan": plan, "runs": runs}, renamed, dropped


# Per-invocation fields (speed switches, the cost model, the budget): dropped from a merged plan.
_PER_RUN = ("compile_eval", "eval_batch", "parallel", "estimate_hours", "cost_model", "budget", "trainings", "teacher",
            "earlier_runs")


def merge(results: list[tuple[dict, str]], study: str | None = None) -> dict:
    """One study.json from several runs of the same study (other arms or seeds, other directories).

    Refuses files whose setup differs (any of `_MUST_AGREE`), an arm whose model differs between
    files (its cache fingerprint covers the model config and the teacher path), and an (arm, seed)
    that two files report with different numbers; the same (arm, seed) reported twice identically
    (a resumed job) is kept once, with the fields only the later report has (e.g. `train_s`). A
    file of another study contributes the arms whose switches equal one of the first file's study
    (renamed to it); its other arms are left out, and both are listed. `study` names the study to
    merge into instead of the first file's (e.g. `baseline` from a factorial's two end arms)."""
    from futureduet.studies.specs import get_study

    if not results:
        raise ValueError("nothing to merge")
    for result, where in results:
        _require_study(result, where)
    target = study or results[0][0]["plan"]["study"]
    get_study(target)  # an unknown name fails here, with the list of studies
    renamed, dropped = [], []
    converted = []
    for result, where in results:
        if result["plan"]["study"] != target:
            result, r_, d_ = _into_study(result, target)
            if not result["plan"]["arms"]:
                raise ValueError(f"{where}: none of its arms ({', '.join(d_)}) has the switches of an arm of "
                                 f"study '{target}'")
            renamed += r_
            dropped += d_
        converted.append((result, where))
    results = converted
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
        fp, base_fp = plan.get("data_fingerprint"), base.get("data_fingerprint")
        if fp and base_fp:  # the demos' content: the same demos may lie elsewhere (regenerated, copied)
            if fp != base_fp:
                raise ValueError(f"cannot merge {where} with {first_where}: trained on other demos "
                                 f"(content fingerprint {fp[:12]} against {base_fp[:12]})")
        elif plan.get("data") and base.get("data") and plan["data"] != base["data"]:  # older files: the path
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
                runs[k] = ({**r, **old}, old_where)  # a later report may add fields (its cost) the first lacked
                continue
            runs[k] = (r, where)
    spec_order = {a.name: i for i, a in enumerate(get_study(base["study"]).arms)}
    names = sorted(arms, key=lambda n: (spec_order.get(n, len(spec_order)), n))
    plan = {k: v for k, v in base.items() if k not in _PER_RUN}
    plan.update(arms=[arms[n] for n in names], seeds=sorted({s for _, s in runs}),
                # Each source once, in first-seen order: re-merging a merged file would repeat its sources.
                merged_from=list(dict.fromkeys(w for r, where in results
                                               for w in (r["plan"].get("merged_from") or [where]))))
    for key, new in (("renamed_arms", renamed), ("dropped_arms", dropped)):
        kept = list(dict.fromkeys([*(plan.get(key) or []), *new]))
        if kept:
            plan[key] = kept
    rows = [runs[k][0] for k in sorted(runs, key=lambda k: (names.index(k[0]), k[1]))]
    summary = summarize_runs(rows, names, plan["tasks"], plan.get("eval_episodes_per_task"))
    return {"plan": plan, "runs": rows, "summary": summary, "orderings": paper_orderings(plan, rows),
            "effects": main_effects(plan, rows)}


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
    from futureduet.studies.specs import get_study

    spec = get_study(result["plan"]["study"])
    paper = [(i, spec.arm(a).paper) for i, a in enumerate(arms)
             if a in {x.name for x in spec.arms} and spec.arm(a).paper is not None]
    if paper:  # the paper's number as a black tick on each bar (RoboTwin: a reference, not a target)
        ax.scatter([i for i, _ in paper], [v for _, v in paper], marker="_", s=300, color="black", zorder=3,
                   label=f"paper ({spec.paper_source}, RoboTwin)")
        ax.legend(fontsize=7, loc="upper right")
    ax.set_xticks(range(len(arms)), arms, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("success (%), 95% interval")
    # Headroom above 100 for the legend, so it never hides a paper tick (they reach 94).
    ax.set_ylim(0, 118 if paper else 100)
    ax.set_yticks(range(0, 101, 20))
    plan = result["plan"]
    ax.set_title(f"{plan['study']} study on {plan['suite']} ({plan.get('setting', '')})", fontsize=10)
    fig.tight_layout()
    fig.savefig(root / "study.png", dpi=120)
    plt.close(fig)
    effects = result.get("effects") or []
    if effects:
        _effects_plot(effects, root / "effects.png", f"{plan['study']} study on {plan['suite']} ({plan.get('setting', '')})")


def _effects_plot(rows: list[dict], path: Path, title: str) -> None:
    """A forest plot of the main effects: ours with the episode interval (thick) and, from 3 seeds
    on, the interval over training seeds (thin), the paper's difference as a black tick."""
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 0.6 * len(rows) + 1.4))
    for i, r in enumerate(rows):
        y = len(rows) - 1 - i
        d, (lo, hi) = 100 * r["diff"], r["ci95"]
        over = r.get("ci95_over_seeds")
        if over is not None:
            ax.plot([100 * over[0], 100 * over[1]], [y, y], color="C0", lw=1, alpha=0.6,
                    label="95% over training seeds (t)" if i == 0 else None)
        ax.plot([100 * lo, 100 * hi], [y, y], color="C0", lw=4, label="95% over episodes" if i == 0 else None)
        ax.plot([d], [y], "o", color="C0")
        if r["paper_diff"] is not None:
            ax.scatter([r["paper_diff"]], [y], marker="|", s=200, color="black", zorder=3,
                       label="paper (RoboTwin)" if i == 0 else None)
    ax.axvline(0, color="grey", lw=0.8)
    ax.set_yticks(range(len(rows)), [f"{r['effect'].split(' (')[0]} ({len(r['seeds'])} seeds)" for r in reversed(rows)],
                  fontsize=8)
    ax.set_xlabel("effect on mean success (points)")
    ax.set_title(f"main effects, {title}", fontsize=10)
    ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
