"""`make demo` / `python -m futureduet demo`: the embedded main job end to end on a CPU.

    demos (mw-quick, scripted experts, with norm stats) -> teacher pretrain -> target cache
    -> train the tiny FutureDuet -> eval sim -> OUT/run/report.md (+ losses.png, rollout videos)

Every stage is a typed stage of `futureduet.pipeline`, run in this process, under its one
skip/resume rule: re-running after an interruption skips finished stages and continues the rest.
Sized to finish in about 30 minutes on 2 CPU cores (README, "what to expect"); the tiny model
trains with the CPU recipe of docs/recipe.md (2,000 steps, lr 3e-4, EMA) for about 17 minutes.

    python -m futureduet demo [--out demo_out] [--episodes 10] [--teacher-steps 100]
                              [--train-steps 2000] [--batch-size 8] [--eval-episodes 20]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

# Before torch is imported: one OpenMP thread per process. The demo's models are tiny, and on a
# 2-core machine spin-waiting threads made steps and rollouts several times slower (training/cli.py).
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")

from futureduet.training.recipe import (  # torch-free: imported after the env defaults above
    TINY_RECIPE,
    recipe_for,
)

SUITE = "mw-quick"
PRESET = "tiny"


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="futureduet demo", description="the embedded main job end to end")
    p.add_argument("--out", default="demo_out")
    p.add_argument("--episodes", type=int, default=10, help="expert demos per task")
    p.add_argument("--teacher-steps", type=int, default=100)
    p.add_argument("--train-steps", type=int, default=TINY_RECIPE["steps"])
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--eval-episodes", type=int, default=20, help="evaluation episodes per task")
    p.add_argument("--workers", type=int, default=1, help="sim worker processes (demos, eval)")
    p.add_argument("--threads", type=int, default=1, help="torch threads for training")
    return p


def main(argv: list[str] | None = None) -> int:
    a = _parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    import torch

    torch.set_num_threads(a.threads)
    from futureduet import pipeline as pl
    from futureduet.configs import get_config
    from futureduet.configs.overrides import with_teacher
    from futureduet.eval.sim_eval import EvalConfig
    from futureduet.sim.demos import DemoConfig
    from futureduet.training.checkpointing import ResumeError
    from futureduet.training.config import TrainConfig

    root = Path(a.out)
    root.mkdir(parents=True, exist_ok=True)
    data, teacher, cache, run = root / "data", root / "teacher", root / "cache", root / "run"
    progress = sys.stderr.isatty()
    stage = pl.Timer(root / "timings.json")
    model = get_config(PRESET)
    try:
        stage(pl.demos, DemoConfig(suite=SUITE, setting="clean", episodes=a.episodes, out=str(data),
                                   workers=a.workers, progress=progress))  # also writes norm_stats.json
        stage(pl.teacher, pl.TeacherConfig(model=model, data=(str(data),), out=str(teacher), steps=a.teacher_steps,
                                           progress=progress))
        model = with_teacher(model, str(teacher))
        stage(pl.cache, pl.CacheConfig(model=model, data=str(data), out=str(cache), progress=progress))
        trained = stage(pl.train, TrainConfig(
            model=model, out=str(run), data=str(data), cache=str(cache), **dict(recipe_for(model), steps=a.train_steps),
            batch_size=a.batch_size, save_every=max(a.train_steps // 4, 1), keep_last=2, threads=a.threads,
            num_workers=1, progress=progress))
        ev = stage(pl.evaluate, EvalConfig(policy=str(trained["deployed"]), suite=SUITE, episodes=a.eval_episodes,
                                           out=str(run / "eval"), workers=a.workers, videos=4, progress=progress))
    except (pl.StageError, ResumeError, ValueError, FileNotFoundError) as e:  # bad input: one line, as each command
        raise SystemExit(f"futureduet demo: error: {e}") from None
    intro = (f"{a.episodes} expert demos per task -> teacher ({a.teacher_steps} steps) -> cache -> "
             f"{a.train_steps} training steps (batch {a.batch_size}) -> {a.eval_episodes} evaluation episodes per task.")
    rep = pl.report(pl.ReportConfig(run=str(run), eval=str(ev["eval"]), out=str(run / "report.md"),
                                    title=f"FutureDuet demo: tiny preset on {SUITE}", intro=intro,
                                    stages_s=tuple(stage.times.items())))
    mean = json.loads(ev["results"].read_text())["mean_success"]
    print(f"\nfutureduet demo: done in {stage.total / 60:.1f} min; mean success on {SUITE} {mean:.3f}; "
          f"report {rep['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
