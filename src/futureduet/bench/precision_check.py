"""`futureduet bench precision DIR`: does bf16 train like fp32? The summary of
scripts/precision_equivalence.sh's runs (DIR/<precision>/seed_<s>/run and .../eval).

The loss curve of each run is cut into `--windows` equal spans of steps and averaged per span
(one step's loss is mostly flow-matching noise). A bf16 run and the fp32 run of the same seed
share initial weights, data order and noise draws, so their difference per window is what the
precision changes. bf16 "trains the same" when that paired difference (root mean square over
seeds and windows) is smaller than the difference between two fp32 runs of different seeds
(root mean square over seed pairs and windows): the ratio `paired_over_seed_rms` < 1.

Also reported, for reading the curves: the fp32 seeds' band (min to max per window, widened by
`--slack` of its width) and the bf16 windows outside it. The band is not the verdict: with three
fp32 seeds, a fourth fp32 run lands outside the other three's range in half the windows (for
exchangeable runs, 2 chances in 4), so it flags equivalent runs. Success on the evaluation suite
is listed per run beside the fp32 mean. Writes DIR/summary.json and DIR/curves.png (the fp32 band
with the bf16 curves) and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path


def _curve(metrics: Path, key: str, windows: int) -> list[float]:
    rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    vals = [r[key] for r in rows if key in r and isinstance(r[key], (int, float))]
    if len(vals) < windows:
        raise ValueError(f"{metrics}: {len(vals)} logged steps cannot fill {windows} windows")
    n = len(vals) // windows
    return [statistics.fmean(vals[i * n:(i + 1) * n]) for i in range(windows)]


def summarize(root: Path, key: str = "total", windows: int = 10, slack: float = 0.1) -> dict:
    runs: dict[str, dict[int, dict]] = {}
    for metrics in sorted(root.glob("*/seed_*/run/metrics.jsonl")):
        prec, seed = metrics.parts[-4], int(metrics.parts[-3].removeprefix("seed_"))
        res = metrics.parent.parent / "eval" / "results.json"
        runs.setdefault(prec, {})[seed] = {
            "curve": _curve(metrics, key, windows),
            "success": json.loads(res.read_text())["mean_success"] if res.is_file() else None}
    if "no" not in runs or "bf16" not in runs:
        raise ValueError(f"{root}: needs runs of both precisions (no/seed_*/run and bf16/seed_*/run)")
    fp = list(runs["no"].values())
    lo = [min(r["curve"][w] for r in fp) for w in range(windows)]
    hi = [max(r["curve"][w] for r in fp) for w in range(windows)]
    # The band a bf16 window must fall in: the fp32 seeds' range widened by `slack` of its width.
    pad = [slack * (h - lo_) for lo_, h in zip(lo, hi)]
    band = [[a - p for a, p in zip(lo, pad)], [b + p for b, p in zip(hi, pad)]]
    outside = {seed: [w for w in range(windows) if not band[0][w] <= r["curve"][w] <= band[1][w]]
               for seed, r in runs["bf16"].items()}
    succ = {p: {s: r["success"] for s, r in rs.items()} for p, rs in runs.items()}
    fp_succ = [v for v in succ["no"].values() if v is not None]
    paired = {seed: [b - f for b, f in zip(r["curve"], runs["no"][seed]["curve"])]
              for seed, r in runs["bf16"].items() if seed in runs["no"]}
    seeds = sorted(runs["no"])
    between = [runs["no"][a]["curve"][w] - runs["no"][b]["curve"][w]
               for i, a in enumerate(seeds) for b in seeds[i + 1:] for w in range(windows)]
    paired_rms = _rms([d for ds in paired.values() for d in ds]) if paired else None
    seed_rms = _rms(between) if between else None
    ratio = paired_rms / seed_rms if paired_rms is not None and seed_rms else None
    if len(fp) < 2:
        verdict = "one fp32 seed: no seed-to-seed spread to compare against"
    elif ratio is None:
        verdict = "no bf16 run shares a seed with an fp32 run: no paired difference"
    else:
        verdict = "bf16 within the fp32 seed spread" if ratio < 1 else "bf16 leaves the fp32 seed spread"
    return {
        "key": key, "windows": windows, "slack": slack, "fp32_seeds": seeds,
        "bf16_seeds": sorted(runs["bf16"]), "fp32_range": [lo, hi], "fp32_band": band,
        "curves": {p: {s: r["curve"] for s, r in rs.items()} for p, rs in runs.items()},
        "paired_difference": paired, "paired_rms": paired_rms, "seed_to_seed_rms": seed_rms,
        "paired_over_seed_rms": ratio, "bf16_windows_outside_fp32_range": outside, "verdict": verdict,
        "success": succ, "fp32_mean_success": statistics.fmean(fp_succ) if fp_succ else None,
    }


def _rms(values: list[float]) -> float:
    return statistics.fmean(v * v for v in values) ** 0.5


def table(s: dict) -> str:
    lines = [f"| run | {' | '.join(f'w{w}' for w in range(s['windows']))} | success |",
             "|---|" + "---:|" * (s["windows"] + 1)]
    for p, curves in s["curves"].items():
        for seed, c in curves.items():
            succ = s["success"][p][seed]
            lines.append(f"| {p} seed {seed} | {' | '.join(f'{v:.3f}' for v in c)} | "
                         f"{'-' if succ is None else f'{succ:.2f}'} |")
    out = "\n".join(lines)
    if s["paired_over_seed_rms"] is not None:
        out += (f"\n\nbf16 minus fp32, same seed: {s['paired_rms']:.4f} (rms); fp32 seed minus seed: "
                f"{s['seed_to_seed_rms']:.4f}; ratio {s['paired_over_seed_rms']:.3f}")
    n_out = sum(map(len, s["bf16_windows_outside_fp32_range"].values()))
    out += f"\nbf16 windows outside the fp32 band: {n_out} of {len(s['bf16_seeds']) * s['windows']}"
    return out + f"\n\n{s['verdict']}"


def plot(s: dict, path: Path) -> Path:
    """The fp32 seeds' band (min to max per window, with the slack) and every bf16 curve in it."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    w = list(range(1, s["windows"] + 1))
    band_lo, band_hi = s["fp32_band"]
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.fill_between(w, band_lo, band_hi, color="tab:blue",
                    alpha=0.2, label=f"fp32 seed range (+{s['slack']:.0%} slack)")
    for prec, color in (("no", "tab:blue"), ("bf16", "tab:orange")):
        for i, (seed, c) in enumerate(sorted(s["curves"].get(prec, {}).items())):
            ax.plot(w, c, color=color, lw=1.2, marker="o", ms=3,
                    label=f"{'fp32' if prec == 'no' else prec} (seeds {', '.join(map(str, sorted(s['curves'][prec])))})"
                    if i == 0 else None)
    ax.set_xlabel(f"window of steps (1/{s['windows']} of the run each)")
    ax.set_ylabel(f"mean '{s['key']}' loss in the window")
    ax.set_title(s["verdict"], fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="futureduet bench precision", description=__doc__.split("\n")[0])
    p.add_argument("dir", help="the output folder of scripts/precision_equivalence.sh")
    p.add_argument("--key", default="total", help="loss term to compare (metrics.jsonl key)")
    p.add_argument("--windows", type=int, default=10)
    p.add_argument("--slack", type=float, default=0.1)
    a = p.parse_args(argv)
    try:
        s = summarize(Path(a.dir), a.key, a.windows, a.slack)
    except (ValueError, FileNotFoundError) as e:
        print(f"futureduet bench precision: error: {e}", file=sys.stderr)
        return 2
    (Path(a.dir) / "summary.json").write_text(json.dumps(s, indent=2))
    plot(s, Path(a.dir) / "curves.png")
    print(table(s))
    return 0
