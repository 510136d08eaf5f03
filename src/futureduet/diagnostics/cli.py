"""`futureduet diagnose readout ...`: attention readout and K/V intervention on matched queries;
`futureduet diagnose openloop ...`: a checkpoint's action error on recorded episodes (openloop.py)."""

from __future__ import annotations

import argparse
import sys


def _layers(text: str) -> tuple[int, ...] | None:
    if text in ("all", ""):
        return None
    return tuple(int(x) for x in text.split(","))


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="futureduet diagnose", description="frozen-checkpoint diagnostics")
    sub = p.add_subparsers(dest="command")
    s = sub.add_parser("readout", help="RR(O), RR(G), OCE (attention) and R(O), R(G) (K/V intervention)")
    s.add_argument("--checkpoint", action="append", required=True,
                   help="checkpoint directory; repeat to compare several on the same queries (the first is the reference)")
    s.add_argument("--label", action="append", default=[], help="a name per --checkpoint, in order")
    s.add_argument("--data", required=True, help="a `futureduet sim demos` dataset (with oracle/)")
    s.add_argument("--out", required=True, help="output directory")
    s.add_argument("--queries", type=int, default=48)
    s.add_argument("--seed", type=int, default=0, help="query selection, noise and background draws")
    s.add_argument("--attention-layers", default="-2,-1", help="joint blocks whose attention is read")
    s.add_argument("--kv-layers", default="all", help="joint blocks where K/V are replaced ('all' or e.g. -2,-1)")
    s.add_argument("--draws", type=int, default=4, help="size-matched background sets per region and query")
    s.add_argument("--min-cover", type=float, default=0.2, help="token area fraction that puts it in a region")
    s.add_argument("--steps", type=int, default=None, help="Euler steps (default: the checkpoint's)")
    s.add_argument("--no-intervention", action="store_true", help="attention readout only")
    s.add_argument("--heatmaps", type=int, default=6)
    s.add_argument("--no-progress", action="store_true")
    o = sub.add_parser("openloop", help="action error of the policy's chunks on recorded episodes, "
                       "against the dataset's actions and the mean action")
    o.add_argument("--checkpoint", required=True, help="checkpoint directory (e.g. RUN/deployed)")
    o.add_argument("--data", required=True, help="a LeRobot dataset: the training data or held-out demos")
    o.add_argument("--out", required=True, help="output directory (openloop.json, openloop.md)")
    o.add_argument("--episodes-per-task", type=int, default=5, help="the first N episodes of each task")
    o.add_argument("--replan-steps", type=int, default=None, help="default: the checkpoint's")
    o.add_argument("--split", default="auto", choices=("auto", "train", "held-out"),
                   help="label of the episodes; auto: 'train' if the run's train_config.json names --data")
    o.add_argument("--seed", type=int, default=0, help="the policy's noise seed")
    o.add_argument("--steps", type=int, default=None, help="flow steps (default: the checkpoint's)")
    o.add_argument("--swap-views", default="none", choices=("none", "main", "wrist", "all"),
                   help="show each episode these cameras' frames from the next episode of its task "
                        "(state and prompt kept): how much the chunks read the scene")
    o.add_argument("--no-progress", action="store_true")
    return p


def _openloop(args) -> int:
    from futureduet.diagnostics.openloop import OpenLoopConfig, markdown, run_openloop

    cfg = OpenLoopConfig(checkpoint=args.checkpoint, data=args.data, out=args.out,
                         episodes_per_task=args.episodes_per_task, replan_steps=args.replan_steps,
                         split=args.split, seed=args.seed, num_steps=args.steps, swap_views=args.swap_views,
                         progress=not args.no_progress)
    try:
        result = run_openloop(cfg)
    except (ValueError, FileNotFoundError) as e:  # DataError is a ValueError
        print(f"futureduet diagnose: error: {e}", file=sys.stderr)
        return 2
    print(markdown(result))
    print(f"results in {args.out}/openloop.json, openloop.md")
    return 0


def main(argv: list[str]) -> int:
    p = _parser()
    args = p.parse_args(argv)
    if args.command == "openloop":
        return _openloop(args)
    if args.command != "readout":
        p.print_help(sys.stderr)
        return 2
    from futureduet.diagnostics.report import markdown
    from futureduet.diagnostics.run import DiagnoseConfig, run_diagnostics

    try:
        cfg = DiagnoseConfig(
            checkpoints=tuple(args.checkpoint), labels=tuple(args.label), data=args.data, out=args.out,
            queries=args.queries, seed=args.seed, attention_layers=_layers(args.attention_layers) or (-2, -1),
            kv_layers=_layers(args.kv_layers), draws=args.draws, min_cover=args.min_cover,
            num_steps=args.steps, intervention=not args.no_intervention, heatmaps=args.heatmaps,
            progress=not args.no_progress)
        results = run_diagnostics(cfg)
    except (ValueError, FileNotFoundError) as e:
        print(f"futureduet diagnose: error: {e}", file=sys.stderr)
        return 2
    print(markdown(results))
    print(f"results in {args.out}/diagnostics.json, diagnostics.md, metrics.png, heatmaps.png")
    return 0
