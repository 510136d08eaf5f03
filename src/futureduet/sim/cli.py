"""`futureduet sim demos|show|list`: the embedded benchmark's command line."""

from __future__ import annotations

import argparse
import sys

from futureduet.sim.suites import SETTINGS, SUITES, UnknownNameError


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="futureduet sim", description="embedded benchmark")
    sub = p.add_subparsers(dest="command")

    d = sub.add_parser("demos", help="record expert demos as a LeRobot v3.0 dataset + oracle targets")
    d.add_argument("--suite", required=True, help=f"one of: {', '.join(SUITES)}")
    d.add_argument("--setting", default="clean", help=f"one of: {', '.join(SETTINGS)}")
    d.add_argument("--episodes", type=int, required=True, help="successful episodes per task")
    d.add_argument("--out", required=True, help="output directory (re-running resumes)")
    d.add_argument("--workers", type=int, default=1, help="parallel worker processes")
    d.add_argument("--image-size", type=int, default=64, help="square image side, all cameras")
    d.add_argument("--seed", type=int, default=0, help="first demo seed (seeds < 1,000,000)")
    d.add_argument("--tasks", default="", help="comma-separated subset of the suite's tasks")
    d.add_argument("--tail-steps", type=int, default=4, help="extra steps recorded after success")
    d.add_argument("--action-noise", type=float, default=0.0, metavar="SIGMA",
                   help="DART: execute the expert's action plus Ornstein-Uhlenbeck noise of this std "
                        "(action units), record the expert's own action (default 0: clean demos)")
    d.add_argument("--action-noise-tau", type=float, default=10.0, metavar="STEPS",
                   help="correlation time of --action-noise in control steps (default 10)")
    d.add_argument("--no-progress", action="store_true")

    s = sub.add_parser("show", help="grid of frames with oracle mask and skeleton overlays")
    s.add_argument("dir", help="a `sim demos` output directory")
    s.add_argument("--episode", type=int, default=0)
    s.add_argument("--out", required=True, help="PNG file to write")
    s.add_argument("--frames", type=int, default=8, help="frames in the grid")

    sub.add_parser("list", help="list suites and their tasks")
    return p


def main(argv: list[str]) -> int:
    p = _parser()
    args = p.parse_args(argv)
    try:
        if args.command == "demos":
            from futureduet.sim.demos import DemoConfig, run_demos

            cfg = DemoConfig(suite=args.suite, setting=args.setting, episodes=args.episodes,
                             out=args.out, workers=args.workers, image_size=args.image_size,
                             seed=args.seed, tail_steps=args.tail_steps, progress=not args.no_progress,
                             action_noise=args.action_noise, action_noise_tau=args.action_noise_tau,
                             tasks=tuple(t for t in args.tasks.split(",") if t))
            report = run_demos(cfg)
            print(f"wrote {report['episodes']} episodes / {report['frames']} frames to {args.out} "
                  f"(expert kept fraction {report['kept_fraction']:.2f}, "
                  f"{report['generation']['env_steps_per_s']:.0f} env steps/s)")
            return 0
        if args.command == "show":
            from futureduet.sim.show import show_episode

            path = show_episode(args.dir, args.episode, args.out, args.frames)
            print(f"wrote {path}")
            return 0
        if args.command == "list":
            for name, suite in SUITES.items():
                print(f"{name}: {suite.description}")
                for t in suite.tasks:
                    print(f"  {t.name:<24} {t.instruction}")
            return 0
    except (UnknownNameError, ValueError, FileNotFoundError, FileExistsError) as e:
        print(f"futureduet sim: error: {e}", file=sys.stderr)
        return 2
    p.print_help(sys.stderr)
    return 2
