"""`futureduet diagnose readout ...`: attention readout and K/V intervention on matched queries."""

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
    return p


def main(argv: list[str]) -> int:
    p = _parser()
    args = p.parse_args(argv)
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
