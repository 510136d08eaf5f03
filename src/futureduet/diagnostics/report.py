"""Tables and figures of a diagnostics run: diagnostics.md, metrics.png, heatmaps.png."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from futureduet.diagnostics.metric_names import METRIC_NAMES

# OCE is a fraction of the grid diagonal (~0.1) whose changes are in the third decimal.
_DECIMALS = {"OCE": 3}


def _cell(s: dict, metric: str = "") -> str:
    if not s["n"]:
        return "n/a"
    d = _DECIMALS.get(metric, 2)
    return f"{s['mean']:.{d}f} ± {s['sem']:.{d}f}"


def markdown(results: dict) -> str:
    labels = list(results["checkpoints"])
    head = "| checkpoint | pathway | main targets | " + " | ".join(METRIC_NAMES.values()) + " |"
    lines = [head, "|" + "---|" * (3 + len(METRIC_NAMES))]
    for lab in labels:
        r = results["checkpoints"][lab]
        s = r["summary"]["all"]
        lines.append(f"| {lab} | {r['wrist_pathway']} | {'+'.join(r['main_targets']) or '-'} | "
                     + " | ".join(_cell(s[m], m) for m in METRIC_NAMES) + " |")
    n = len(results["queries"])
    legend = (f"Mean ± standard error over {n} matched queries (the same frames, noise and "
              "background draws for every checkpoint). RR: attention on the region per token / on "
              "the background per token (1 = by size). OCE: attention centroid to object centre, "
              "fraction of the token-grid diagonal (lower is better). R: action change when the "
              "region's K/V are replaced by the mean main-view K/V / the change for size-matched "
              "background sets.")
    lines += ["", legend]
    if len(labels) > 1:
        ref = labels[0]
        lines += ["", (f"Change against `{ref}`, paired over the matched queries: mean difference ± standard "
                       "error [95% interval]; **bold** where the interval excludes 0:"), "",
                  "| checkpoint | " + " | ".join(f"Δ {v}" for v in METRIC_NAMES.values()) + " |",
                  "|" + "---|" * (1 + len(METRIC_NAMES))]
        for lab in labels[1:]:
            cells = []
            for m in METRIC_NAMES:
                c = results.get("changes", {}).get(lab, {}).get(m)
                if c is None or not c["n"]:
                    cells.append("n/a")
                    continue
                d = _DECIMALS.get(m, 2)
                text = f"{c['mean']:+.{d}f} ± {c['sem']:.{d}f} [{c['ci95'][0]:+.{d}f}, {c['ci95'][1]:+.{d}f}]"
                cells.append(f"**{text}**" if c["separated"] else text)
            lines.append(f"| {lab} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def write_report(results: dict, maps: dict, source, queries, out: Path, heatmaps: int = 6) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    (out / "diagnostics.md").write_text(markdown(results))
    labels = list(results["checkpoints"])
    # Bar chart: one panel per metric, one bar per checkpoint (mean ± sem).
    fig, axes = plt.subplots(1, len(METRIC_NAMES), figsize=(3.0 * len(METRIC_NAMES), 3.0))
    for ax, (m, name) in zip(axes, METRIC_NAMES.items()):
        s = [results["checkpoints"][lab]["summary"]["all"][m] for lab in labels]
        ax.bar(range(len(labels)), [x["mean"] for x in s], yerr=[x["sem"] for x in s],
               color=[f"C{i}" for i in range(len(labels))], capsize=3)
        ax.set_xticks(range(len(labels)), labels, rotation=30, ha="right", fontsize=7)
        ax.set_title(name, fontsize=9)
        if m != "OCE":
            ax.axhline(1.0, color="grey", lw=0.8, ls="--")
    fig.tight_layout()
    fig.savefig(out / "metrics.png", dpi=120)
    plt.close(fig)
    # Heatmaps: main image with each checkpoint's attention, object (red) and robot (blue) outlines.
    k = min(heatmaps, len(queries))
    if k == 0:
        return
    fig, axes = plt.subplots(k, len(labels), figsize=(2.2 * len(labels), 2.2 * k), squeeze=False)
    for i, q in enumerate(queries[:k]):
        image, obj, robot = source.oracle(q)
        h, w = image.shape[:2]
        for j, lab in enumerate(labels):
            ax = axes[i, j]
            ax.imshow(image)
            ax.imshow(maps[lab][i], cmap="inferno", alpha=0.55, extent=(0, w, h, 0), interpolation="nearest")
            if obj.any():
                ax.contour(obj.astype(float), levels=[0.5], colors="red", linewidths=0.8)
            if np.asarray(robot).max() > 0:
                ax.contour(np.asarray(robot, dtype=float), levels=[0.5], colors="deepskyblue", linewidths=0.6)
            ax.set_xticks([]), ax.set_yticks([])
            if i == 0:
                ax.set_title(lab, fontsize=8)
            if j == 0:
                ax.set_ylabel(f"{q.task}\nep {q.episode} t {q.frame}", fontsize=6)
    fig.tight_layout()
    fig.savefig(out / "heatmaps.png", dpi=120)
    plt.close(fig)
