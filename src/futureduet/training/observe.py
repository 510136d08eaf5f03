"""What a run shows while it trains: RUN/metrics.jsonl, TensorBoard, W&B, and a tqdm bar.

Only the main process logs. `metrics.jsonl` has one JSON object per logged step with `step`,
every loss term by name (`total`, `act`, `rgb`, `mask`, `skeleton`, `wrist`), `lr`, `grad_norm`,
`samples_per_s`, and for evaluations `eval/success` (+ per task). On resume the file is cut back
to the resumed step so each step appears once.
"""

from __future__ import annotations

import json
import math
import sys
import time
from pathlib import Path


class RunLogger:
    def __init__(self, run: Path, *, enabled: bool, start_step: int, total_steps: int, progress: bool,
                 tensorboard: bool, wandb: bool, wandb_project: str, config: dict):
        self.enabled = enabled
        self.run = run
        self.total = total_steps
        self._bar = self._tb = self._wandb = None
        self._t_last = time.perf_counter()
        self._t0 = self._t_last
        self._start = start_step
        if not enabled:
            return
        run.mkdir(parents=True, exist_ok=True)
        self.path = run / "metrics.jsonl"
        _truncate_after(self.path, start_step)
        self._f = self.path.open("a")
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter

                # purge_step drops events past the resumed step, as in metrics.jsonl
                self._tb = SummaryWriter(str(run / "tb"), purge_step=start_step + 1 if start_step else None)
            except ImportError:
                print("warning: tensorboard is not installed; logging to metrics.jsonl only", file=sys.stderr)
        if wandb:
            try:
                import wandb as wb
            except ImportError:
                print("warning: --wandb asked but wandb is not installed (`pip install wandb`); skipping",
                      file=sys.stderr)
            else:
                self._wandb = wb.init(project=wandb_project, dir=str(run), config=config, resume="allow",
                                      id=_wandb_id(run))
        if progress:
            from tqdm.auto import tqdm

            self._bar = tqdm(total=total_steps, initial=start_step, desc="train", dynamic_ncols=True,
                             unit="step", file=sys.stderr)

    def log(self, step: int, values: dict[str, float], samples: int = 0) -> dict:
        """Log one step; `samples` (all ranks) since the previous call gives samples/s."""
        now = time.perf_counter()
        dt = max(now - self._t_last, 1e-9)
        self._t_last = now
        row = {"step": step, **{k: _clean(v) for k, v in values.items()}}
        if samples:
            row["samples_per_s"] = samples / dt
            row["step_time_s"] = dt
        if not self.enabled:
            return row
        self._f.write(json.dumps(row) + "\n")
        self._f.flush()
        for k, v in row.items():
            if self._tb is not None and k != "step" and isinstance(v, (int, float)) and math.isfinite(v):
                self._tb.add_scalar(_tb_name(k), v, step)
        if self._wandb is not None:
            self._wandb.log({_tb_name(k): v for k, v in row.items() if k != "step"}, step=step)
        if self._bar is not None:
            self._bar.n = step
            post = {k: f"{row[k]:.3f}" for k in ("total", "act", "rgb", "mask", "skeleton", "wrist") if k in row}
            if "lr" in row:
                post["lr"] = f"{row['lr']:.1e}"
            if "samples_per_s" in row:
                post["samp/s"] = f"{row['samples_per_s']:.1f}"
            self._bar.set_postfix(post, refresh=False)
            self._bar.refresh()  # tqdm's own rate gives the ETA
        return row

    def log_eval(self, step: int, summary: dict) -> None:
        values = {"eval/success": summary.get("mean_success", float("nan"))}
        for task, r in summary.get("tasks", {}).items():
            values[f"eval/{task}"] = r.get("success", float("nan"))
        self.log(step, values)

    def write(self, msg: str) -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.write(msg, file=sys.stderr)
        else:
            print(msg, file=sys.stderr, flush=True)

    def close(self) -> None:
        if not self.enabled:
            return
        if self._bar is not None:
            self._bar.close()
        if self._tb is not None:
            self._tb.close()
        if self._wandb is not None:
            self._wandb.finish()
        self._f.close()


def _clean(v):
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    v = float(v)
    return v if math.isfinite(v) else str(v)  # JSON has no NaN; keep it visible as a string


def _tb_name(k: str) -> str:
    return k if "/" in k else (f"loss/{k}" if k in ("total", "act", "rgb", "mask", "skeleton", "wrist") else f"train/{k}")


def _wandb_id(run: Path) -> str:
    f = run / "wandb_id.txt"
    if not f.is_file():
        import uuid

        f.write_text(uuid.uuid4().hex[:12])
    return f.read_text().strip()


def _truncate_after(path: Path, step: int) -> None:
    if not path.is_file():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            if int(json.loads(line)["step"]) <= step:
                keep.append(line)
        except (ValueError, KeyError, json.JSONDecodeError):
            continue  # a line cut by a kill mid-write
    path.write_text("".join(x + "\n" for x in keep))


def read_metrics(run: str | Path) -> list[dict]:
    """RUN/metrics.jsonl as a list of records ([] when there is none). The last line of a run
    killed mid-write can be cut off: it is dropped, since a resume rewrites it anyway
    (`_truncate_after`). A malformed line anywhere else means the file was edited or mixed with
    another run's, and raises a ValueError naming the line, instead of a bare JSON error."""
    p = Path(run) / "metrics.jsonl"
    if not p.is_file():
        return []
    lines = [(i, x) for i, x in enumerate(p.read_text().splitlines(), 1) if x.strip()]
    rows = []
    for k, (i, x) in enumerate(lines):
        try:
            row = json.loads(x)
        except json.JSONDecodeError as e:
            if k == len(lines) - 1:
                break  # a line cut by a kill
            raise ValueError(f"{p}:{i}: not a JSON record ({e.msg}); metrics.jsonl holds one object per line") from None
        if not isinstance(row, dict):
            raise ValueError(f"{p}:{i}: a metrics record must be a JSON object, got {type(row).__name__}")  # noqa: TRY004 - bad file content, as above
        rows.append(row)
    return rows
