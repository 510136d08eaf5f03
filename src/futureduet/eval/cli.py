"""`futureduet eval sim ...`: evaluate a policy on the embedded benchmark (eval/sim_eval.py);
`futureduet eval compare ...`: models side by side from their results (eval/compare.py);
`futureduet eval curve ...`: success against a budget (eval/curve.py);
`futureduet eval summary ...`: one pair of models over many comparisons (eval/summary.py)."""

from __future__ import annotations

import argparse
import sys

from futureduet.sim.suites import EVAL_SEED_BASE, SETTINGS, SUITES, UnknownNameError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="futureduet eval", description="evaluate a policy")
    sub = p.add_subparsers(dest="command")
    s = sub.add_parser("sim", help="run a policy on an embedded-benchmark suite")
    s.add_argument("--policy", required=True, help="'expert', a checkpoint directory, or ws://host:port")
    s.add_argument("--suite", required=True, help=f"one of: {', '.join(SUITES)}")
    s.add_argument("--setting", default="clean", help=f"one of: {', '.join(SETTINGS)}")
    s.add_argument("--episodes", type=int, default=None, help="episodes per task (default 20)")
    s.add_argument("--seed", type=int, default=None, help=f"first evaluation seed (default {EVAL_SEED_BASE})")
    s.add_argument("--seeds-from", default=None, metavar="RESULTS.json",
                   help="run exactly the tasks and per-task seeds of another evaluation's results.json")
    s.add_argument("--client", default="exact", choices=("exact", "openpi"),
                   help="ws:// only: 'exact' (RemotePolicy: resets, every executed frame) or 'openpi' "
                        "(plain WebsocketClientPolicy: one query per replan, no extensions)")
    s.add_argument("--out", required=True, help="output directory (re-running resumes)")
    s.add_argument("--workers", type=int, default=1)
    s.add_argument("--max-worker-restarts", type=int, default=2, metavar="N",
                   help="with --workers > 1 or --batch > 1: replace a pool whose worker died (a native crash) up to N times, "
                        "rerunning its unfinished episodes from their start (default 2)")
    s.add_argument("--image-size", type=int, default=None,
                   help="square render side of every camera (default: the policy's main image side, else 64); "
                        "a checkpoint resizes each view to its own size with the training rule")
    s.add_argument("--tasks", default="", help="comma-separated subset of the suite's tasks")
    s.add_argument("--replan-steps", type=int, default=None,
                   help="actions executed per policy call (default: the policy's metadata)")
    s.add_argument("--num-steps", type=int, default=None,
                   help="flow (Euler) steps per action chunk, checkpoints only (default: the checkpoint's config)")
    s.add_argument("--temporal-ensemble", type=float, default=None, metavar="M",
                   help="execute the weighted mean of every chunk covering a step, weight exp(-M*i) for the "
                        "i-th oldest (ACT; M=0.01 there, with --replan-steps 1); default off")
    s.add_argument("--compile", action="store_true",
                   help="checkpoints only: compile the sampling step with inductor in each worker (pays "
                        "~40 s once per worker, then 15-17%% cheaper episodes; docs/performance.md)")
    s.add_argument("--batch", type=int, default=1, metavar="N",
                   help="checkpoints only: run N episodes of a task at once per worker with their policy calls "
                        "batched (same seeds and noise; ~12%% less CPU time, far less wall time where a core is spare; "
                        "docs/performance.md)")
    s.add_argument("--videos", type=int, default=3, help="rollout videos (first episode of N tasks)")
    s.add_argument("--allow-demo-seeds", action="store_true")
    s.add_argument("--no-progress", action="store_true")
    from futureduet.eval import compare, curve, summary

    compare.add_parser(sub)
    curve.add_parser(sub)
    summary.add_parser(sub)
    return p


def main(argv: list[str]) -> int:
    p = _parser()
    args = p.parse_args(argv)
    if args.command in ("compare", "curve", "summary"):
        from futureduet.eval import compare, curve, summary

        return {"compare": compare, "curve": curve, "summary": summary}[args.command].run(args)
    if args.command != "sim":
        p.print_help(sys.stderr)
        return 2
    from futureduet.eval.sim_eval import EvalConfig, markdown_table, run_eval
    from futureduet.eval.worker_pool import WorkerCrashError

    if args.seeds_from and (args.episodes is not None or args.seed is not None):
        print("futureduet eval: error: --seeds-from takes the episodes and seeds from that file; "
              "drop --episodes / --seed", file=sys.stderr)
        return 2
    try:
        cfg = EvalConfig(policy=args.policy, suite=args.suite, setting=args.setting,
                         episodes=20 if args.episodes is None else args.episodes,
                         seed=EVAL_SEED_BASE if args.seed is None else args.seed, out=args.out,
                         workers=args.workers, image_size=args.image_size,
                         tasks=tuple(t for t in args.tasks.split(",") if t), replan_steps=args.replan_steps,
                         num_steps=args.num_steps, temporal_ensemble=args.temporal_ensemble, videos=args.videos, allow_demo_seeds=args.allow_demo_seeds,
                         progress=not args.no_progress, seeds_from=args.seeds_from, client=args.client,
                         compile=args.compile, batch=args.batch, max_worker_restarts=args.max_worker_restarts)
        summary = run_eval(cfg)
    except (UnknownNameError, ValueError, ConnectionError, FileNotFoundError, WorkerCrashError) as e:
        print(f"futureduet eval: error: {e}", file=sys.stderr)
        return 2
    print(markdown_table(summary))
    print(f"mean success {summary['mean_success']:.3f}; results in {args.out}/results.json")
    return 0
