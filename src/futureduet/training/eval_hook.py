"""Periodic evaluation: `eval sim` (eval/sim_eval.py) on the embedded suite with the exported model.

Runs on the main process between steps, on CPU, with few episodes (`--eval-episodes`, default 2
per task) so it costs seconds to minutes, not the training run. Results land in
RUN/eval/step_NNNNNNNN/ (results.json, results.md, videos) and `eval/success` in the logs.
A failing evaluation (e.g. no MuJoCo renderer) is reported and training goes on.
"""

from __future__ import annotations

import sys
from pathlib import Path


def evaluate(policy_dir: Path, cfg, step: int, *, videos: int = 0) -> dict:
    import os

    # Sim workers are new processes: one OpenMP thread each, or tiny-model rollouts crawl (training/cli.py).
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    try:
        from futureduet.eval.sim_eval import EvalConfig, run_eval

        ecfg = EvalConfig(policy=str(policy_dir), suite=cfg.eval_suite, episodes=cfg.eval_episodes,
                          out=str(Path(cfg.out) / "eval" / f"step_{step:08d}"), workers=cfg.eval_workers,
                          tasks=tuple(cfg.eval_tasks),
                          videos=videos, progress=False)  # image_size: the checkpoint's, as `eval sim`
        return run_eval(ecfg)
    except Exception as e:  # noqa: BLE001 - evaluation is advisory; never lose a training run to it
        print(f"warning: evaluation at step {step} failed ({type(e).__name__}: {e}); training continues",
              file=sys.stderr)
        return {"mean_success": float("nan"), "tasks": {}, "error": str(e)}
