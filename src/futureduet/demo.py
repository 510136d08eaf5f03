"""`make demo` / `python -m futureduet demo`: the embedded main job end to end on a CPU.

    demos (mw-quick, scripted experts) -> data stats -> teacher pretrain -> target cache
    -> train the tiny FutureDuet -> eval sim -> OUT/run/report.md (+ losses.png, rollout videos)

Every stage is the project's own command (each part's `main(argv)`), run in this process, and
every stage resumes: re-running after an interruption skips or continues what is done.
Sized to finish in about 30 minutes on 2 CPU cores (README, "what to expect"); the tiny model
trains for minutes, so its success on mw-quick is low: the demo shows the pipeline, not the paper.

    python -m futureduet demo [--out demo_out] [--episodes 10] [--teacher-steps 100]
                              [--train-steps 600] [--batch-size 8] [--eval-episodes 5]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# Before torch is imported: one OpenMP thread per process. The demo's models are tiny, and on a
# 2-core machine spin-waiting threads made steps and rollouts several times slower (training/cli.py).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

SUITE = "mw-quick"
PRESET = "tiny"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="futureduet demo", description="the embedded main job end to end")
    p.add_argument("--out", default="demo_out")
    p.add_argument("--episodes", type=int, default=10, help="expert demos per task")
    p.add_argument("--teacher-steps", type=int, default=100)
    p.add_argument("--train-steps", type=int, default=600)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--eval-episodes", type=int, default=5, help="evaluation episodes per task")
    p.add_argument("--workers", type=int, default=1, help="sim worker processes (demos, eval)")
    p.add_argument("--threads", type=int, default=1, help="torch threads for training")
    return p


class Stages:
    """Runs named stages, prints each with its wall time, and records them for the report."""

    def __init__(self, log: Path):
        self.times: dict[str, float] = {}
        self.log = log
        self.t0 = time.perf_counter()

    def run(self, name: str, fn, *args) -> None:
        print(f"\n=== [{len(self.times) + 1}] {name} ===", flush=True)
        t = time.perf_counter()
        code = fn(*args)
        dt = time.perf_counter() - t
        self.times[name] = dt
        print(f"=== {name}: {dt / 60:.1f} min (total {(time.perf_counter() - self.t0) / 60:.1f} min) ===", flush=True)
        self.log.write_text(json.dumps({"stages_s": self.times, "total_s": time.perf_counter() - self.t0}, indent=2))
        if code not in (0, None):
            raise SystemExit(f"futureduet demo: stage '{name}' failed with exit code {code}")

    @property
    def total(self) -> float:
        return time.perf_counter() - self.t0


def _plot_losses(run: Path, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from futureduet.training.observe import read_metrics

    rows = [r for r in read_metrics(run) if "total" in r]
    fig, ax = plt.subplots(figsize=(7, 4))
    for k in ("total", "act", "rgb", "mask", "skeleton", "wrist"):
        pts = [(r["step"], r[k]) for r in rows if isinstance(r.get(k), float) and r[k] > 0]
        if pts:
            s, v = zip(*pts)
            w = max(len(v) // 30, 1)  # running mean: single-step flow losses are noisy
            sm = [sum(v[max(0, i - w + 1): i + 1]) / len(v[max(0, i - w + 1): i + 1]) for i in range(len(v))]
            ax.plot(s, sm, label=k, lw=1.5 if k in ("total", "act") else 1)
    ax.set_xlabel("step")
    ax.set_ylabel("loss (running mean)")
    ax.set_yscale("log")
    ax.legend(ncol=3, fontsize=8)
    ax.set_title(f"tiny FutureDuet on {SUITE}")
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


def write_report(root: Path, run: Path, eval_dir: Path, stages: Stages, a) -> Path:
    from futureduet.training.observe import read_metrics

    _plot_losses(run, run / "losses.png")
    summary = json.loads((eval_dir / "results.json").read_text())
    rows = [r for r in read_metrics(run) if "act" in r]
    first, last = rows[: max(len(rows) // 10, 1)], rows[-max(len(rows) // 10, 1):]
    sps = [r["samples_per_s"] for r in rows if "samples_per_s" in r]
    videos = [str(Path(os.path.relpath(eval_dir, run)) / v) for v in summary.get("videos", [])]
    lines = [
        f"# FutureDuet demo: tiny preset on {SUITE}",
        "",
        (f"{a.episodes} expert demos per task -> teacher ({a.teacher_steps} steps) -> cache -> "
         f"{a.train_steps} training steps (batch {a.batch_size}) -> {a.eval_episodes} evaluation episodes per task."),
        "",
        "## Stages (wall time)",
        "",
        "| stage | minutes |",
        "|---|---:|",
        *[f"| {k} | {v / 60:.1f} |" for k, v in stages.times.items()],
        f"| **total** | **{stages.total / 60:.1f}** |",
        "",
        "## Training",
        "",
        "![losses](losses.png)",
        "",
        (f"Action loss {sum(r['act'] for r in first) / len(first):.3f} (first 10% of steps) -> "
         f"{sum(r['act'] for r in last) / len(last):.3f} (last 10%); "
         f"median throughput {sorted(sps)[len(sps) // 2]:.1f} samples/s.") if sps else "",
        "",
        "## Success",
        "",
        (eval_dir / "results.md").read_text().strip(),
        "",
        "## Rollouts",
        "",
        *[f"- [{Path(v).name}]({v})" for v in videos],
        "",
        f"Deployed checkpoint: `{run / 'deployed'}` (`futureduet serve --checkpoint ...`).",
        "",
    ]
    out = run / "report.md"
    out.write_text("\n".join(lines))
    return out


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    root = Path(a.out)
    root.mkdir(parents=True, exist_ok=True)
    data, teacher, cache, run = root / "data", root / "teacher", root / "cache", root / "run"
    eval_dir = run / "eval"
    stages = Stages(root / "timings.json")
    import torch

    torch.set_num_threads(a.threads)
    from futureduet.data.cli import main as data_main
    from futureduet.eval.cli import main as eval_main
    from futureduet.sim.cli import main as sim_main
    from futureduet.targets.cli import main as cache_main
    from futureduet.targets.teacher_cli import main as teacher_main
    from futureduet.training.checkpointing import latest_checkpoint, training_finished
    from futureduet.training.cli import main as train_main

    progress = [] if sys.stderr.isatty() else ["--no-progress"]
    stages.run("demos", sim_main, ["demos", "--suite", SUITE, "--setting", "clean", "--episodes", str(a.episodes),
                                   "--out", str(data), "--workers", str(a.workers), *progress])
    stages.run("stats", data_main, ["stats", str(data), "--config", PRESET])
    if (teacher / "model.safetensors").is_file():
        print(f"teacher already trained in {teacher}")
        stages.times["teacher"] = 0.0
    else:
        stages.run("teacher", teacher_main, ["pretrain", "--config", PRESET, "--data", str(data), "--out", str(teacher),
                                             "--steps", str(a.teacher_steps)])
    stages.run("cache", cache_main, ["--config", PRESET, "--data", str(data), "--teacher", str(teacher),
                                     "--out", str(cache)])
    train_args = ["--config", PRESET, "--data", str(data), "--cache", str(cache), "--teacher", str(teacher),
                  "--out", str(run), "--steps", str(a.train_steps), "--batch-size", str(a.batch_size),
                  "--save-every", str(max(a.train_steps // 4, 1)), "--keep-last", "2", "--threads", str(a.threads),
                  "--num-workers", "1"]
    if not sys.stderr.isatty():
        train_args.append("--no-progress")
    if latest_checkpoint(run / "checkpoints") is not None:
        train_args.append("--resume")
    if training_finished(run, a.train_steps):
        print(f"training already finished in {run}")
        stages.times["train"] = 0.0
    else:
        stages.run("train", train_main, train_args)
    stages.run("eval", eval_main, ["sim", "--policy", str(run / "deployed"), "--suite", SUITE, "--episodes",
                                   str(a.eval_episodes), "--out", str(eval_dir), "--workers", str(a.workers),
                                   "--videos", "4", *progress])
    report = write_report(root, run, eval_dir, stages, a)
    mean = json.loads((eval_dir / "results.json").read_text())["mean_success"]
    print(f"\nfutureduet demo: done in {stages.total / 60:.1f} min; mean success on {SUITE} {mean:.3f}; report {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
