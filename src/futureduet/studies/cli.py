"""`futureduet study list|run|report ...`: the paper's controlled studies at embedded scale.

    futureduet study list
    futureduet study run STUDY --out DIR [--seeds 0,1,2] [--parallel 2] [--budget-hours H] [--dry-run]
                         [--model.<field> VALUE ...] ...   (applied to the preset under every arm)
    futureduet study report DIR/study.json [more study.json ...] [--out FILE.md]
"""

from __future__ import annotations

import argparse
import json
import sys

from futureduet.json_files import read_json_object
from futureduet.training.recipe import TINY_RECIPE


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="futureduet study", description="controlled studies (docs/studies.md)")
    sub = p.add_subparsers(dest="command")
    sub.add_parser("list", help="the studies and their arms")
    r = sub.add_parser("run", help="run a study (resumes)")
    r.add_argument("study", help="wrist | factorial | baseline")
    r.add_argument("--out", required=True)
    r.add_argument("--suite", default="mw-quick")
    r.add_argument("--setting", default="randomized")
    r.add_argument("--tasks", default="", help="comma-separated subset of the suite's tasks")
    r.add_argument("--episodes", type=int, default=10, help="expert demos per task")
    r.add_argument("--data", default=None, help="reuse a `sim demos` dataset")
    r.add_argument("--teacher", default=None, help="reuse a pretrained teacher")
    r.add_argument("--teacher-steps", type=int, default=100)
    r.add_argument("--train-steps", type=int, default=TINY_RECIPE["steps"])
    r.add_argument("--batch-size", type=int, default=8)
    r.add_argument("--seeds", default="0", help="training seeds, e.g. 0,1,2 (the paper: three)")
    r.add_argument("--eval-episodes", type=int, default=10, help="evaluation episodes per task and seed")
    r.add_argument("--arms", default="", help="comma-separated subset of the study's arms")
    r.add_argument("--workers", type=int, default=1, help="sim worker processes per job")
    r.add_argument("--compile-eval", action="store_true",
                   help="evaluate with compiled sampling (`eval sim --compile`: 15-17%% cheaper episodes after "
                        "a ~40 s compile per job)")
    r.add_argument("--eval-batch", type=int, default=1, metavar="N",
                   help="evaluate N episodes side by side with batched policy calls (`eval sim --batch`)")
    r.add_argument("--threads", type=int, default=1, help="torch threads per job")
    r.add_argument("--parallel", type=int, default=2,
                   help="jobs (arm, seed) at once, one process each (default 2: one per core of a 2-core CPU)")
    r.add_argument("--budget-hours", type=float, default=None,
                   help="fit seeds x evaluation episodes (then arms) into H wall-clock hours; says what it cut")
    r.add_argument("--progress-every", type=float, default=60.0, help="seconds between progress lines")
    r.add_argument("--readout-queries", type=int, default=0,
                   help="then run `diagnose readout` on the arms' first-seed checkpoints (the paper: 48)")
    r.add_argument("--dry-run", action="store_true", help="print the plan and stop")
    r.add_argument("--no-progress", action="store_true")
    rep = sub.add_parser("report", help="regenerate the tables from study.json files (e.g. committed results/)")
    rep.add_argument("paths", nargs="+", help="study.json files, or study directories holding one")
    rep.add_argument("--out", default=None, help="write the tables to this markdown file too")
    rep.add_argument("--merge", action="store_true",
                     help="one table from several study.json files of the same study and setup (other arms, "
                          "seeds or directories); refuses files whose setup or shared runs disagree")
    rep.add_argument("--as-study", default=None, metavar="STUDY",
                     help="read every file as runs of STUDY: arms with the same switches are renamed to its arms, "
                          "the others left out (e.g. `--as-study baseline` on a factorial study.json)")
    rep.add_argument("--save", default=None, metavar="DIR",
                     help="with --merge (or one path): write DIR/study.json, study.md and study.png (and effects.png), so "
                          "`study report DIR` regenerates the table")
    return p


def _report(paths: list[str], out: str | None, merge: bool = False, save: str | None = None,
            as_study: str | None = None) -> int:
    from pathlib import Path

    from futureduet.studies import report

    if save and not merge and len(paths) > 1:
        raise ValueError("--save writes one study: give one path, or --merge")
    loaded = []
    for p in paths:
        f = Path(p) / "study.json" if Path(p).is_dir() else Path(p)
        if not f.is_file():
            raise FileNotFoundError(f"{p}: no study.json there")
        loaded.append((read_json_object(f), str(f)))
    # One merge serves both: the merged table, and the saved study (a merge of one path recomputes its summary).
    if as_study and not merge and len(paths) > 1:
        merge = True  # several files read as one study are one table
    merged = report.merge(loaded, study=as_study) if merge or save or as_study else None
    parts = ([report.regenerate(merged, where="merged")] if merge or as_study
             else [report.regenerate(r, where=w) for r, w in loaded])
    if save:
        root = Path(save)
        root.mkdir(parents=True, exist_ok=True)
        (root / "study.json").write_text(json.dumps(merged, indent=2))
        report.write_report(merged, root)
        extra = ", effects.png" if merged.get("effects") else ""
        print(f"wrote {root}/study.json, study.md, study.png{extra}", file=sys.stderr)
    text = "\n".join(parts)
    print(text)
    if out:
        Path(out).parent.mkdir(parents=True, exist_ok=True)
        Path(out).write_text(text)
        print(f"wrote {out}", file=sys.stderr)
    return 0


def main(argv: list[str]) -> int:
    from futureduet.configs import ConfigError
    from futureduet.configs.overrides import split_model_words

    p = _parser()
    try:  # `study run ... --model.<field> VALUE`: the common model grammar, applied under every arm
        model_words, argv = split_model_words(list(argv), "futureduet study run")
    except ConfigError as e:
        print(f"futureduet study: error: {e}", file=sys.stderr)
        return 2
    a = p.parse_args(argv)
    if model_words and a.command != "run":
        print(f"futureduet study {a.command}: --model.<field> overrides belong to `study run`", file=sys.stderr)
        return 2
    from futureduet.studies.specs import STUDIES

    if a.command == "list":
        for s in STUDIES.values():
            print(f"{s.name}: {s.description}")
            for arm in s.arms:
                print(f"  {arm.name:<26} {arm.description}")
        return 0
    if a.command == "report":
        try:
            return _report(a.paths, a.out, merge=a.merge, save=a.save, as_study=a.as_study)
        except (FileNotFoundError, ValueError, KeyError) as e:
            print(f"futureduet study report: error: {e}", file=sys.stderr)
            return 2
    if a.command != "run":
        p.print_help(sys.stderr)
        return 2
    from futureduet.sim.suites import UnknownNameError
    from futureduet.studies.report import markdown
    from futureduet.studies.runner import StudyConfig, run_study

    split = lambda s: tuple(x for x in s.split(",") if x)
    try:
        cfg = StudyConfig(study=a.study, out=a.out, suite=a.suite, setting=a.setting, tasks=split(a.tasks),
                          episodes=a.episodes, data=a.data, teacher=a.teacher, teacher_steps=a.teacher_steps,
                          train_steps=a.train_steps, batch_size=a.batch_size,
                          seeds=tuple(int(s) for s in split(a.seeds)), eval_episodes=a.eval_episodes,
                          arms=split(a.arms), workers=a.workers, compile_eval=a.compile_eval, eval_batch=a.eval_batch,
                          threads=a.threads, parallel=a.parallel,
                          budget_hours=a.budget_hours, progress_every=a.progress_every,
                          readout_queries=a.readout_queries, progress=not a.no_progress,
                          model_overrides=tuple(model_words),
                          dry_run=a.dry_run)
        result = run_study(cfg)
    except (UnknownNameError, ValueError, FileNotFoundError, RuntimeError) as e:
        print(f"futureduet study: error: {e}", file=sys.stderr)
        return 2
    if a.dry_run:
        print(json.dumps(result["plan"], indent=2))
        return 0
    print(markdown(result))
    print(f"results in {a.out}/study.json, study.md, study.png" + (", effects.png" if result.get("effects") else ""))
    if result.get("readout"):
        print(f"readout diagnostics in {result['readout']}/diagnostics.md")
    return 0
