"""The embedded pipeline as typed stages: demos -> stats -> teacher -> cache -> train -> eval -> report.

Each stage is a function of a typed config that returns its output paths; `futureduet demo` and
`futureduet study run` compose them (no argv lists of other commands, so a renamed field fails
at import or type-check time, not at run time).

One skip/resume rule for every stage: a stage that finishes writes `OUT/.stage-<name>.json`
holding its key (the config fields that change its outputs, plus the run ids of the stages it
reads). A stage whose marker holds the same key is skipped; any other stage runs, and its own
resume continues partial work (demo staging/, finished cache shards, training checkpoints,
finished evaluation episodes). A stage killed half-way has no marker, so it always runs again;
a stage that re-runs gets a new run id, so every stage that reads it runs again too.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
import time
import uuid
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from futureduet.configs import FutureDuetConfig
from futureduet.eval.sim_eval import EvalConfig
from futureduet.json_files import write_json_atomic
from futureduet.sim.demos import DemoConfig
from futureduet.targets.teacher_settings import PretrainSettings
from futureduet.training.config import TrainConfig

# Fields that change how fast or how loudly a stage runs, not what it writes.
VOLATILE = frozenset({"progress", "workers", "threads", "num_workers", "videos", "log_every", "tensorboard",
                      "save_every", "keep_last", "resume", "stop_at", "eval_every", "eval_workers",
                      # compiled or batched sampling agrees with eager batch-1 sampling up to rounding:
                      # speed switches, not a new result
                      "compile", "batch"})


class StageError(RuntimeError):
    """A stage stopped with a non-zero exit code (training: 3 non-finite, 4 out of memory, 130 interrupted)."""

    def __init__(self, stage: str, code: int):
        super().__init__(f"stage '{stage}' failed with exit code {code}")
        self.stage, self.code = stage, code


@dataclass(frozen=True)
class StatsConfig:
    data: str
    model: FutureDuetConfig | None = None  # whose action_key / state_key to use (default the LeRobot names)
    action_mode: str = "zscore"
    state_mode: str = "zscore"
    out: str | None = None  # default DATA/meta/norm_stats.json
    skip_bad: bool = False


@dataclass(frozen=True, kw_only=True)
class TeacherConfig(PretrainSettings):
    model: FutureDuetConfig
    data: tuple[str, ...]
    out: str
    progress: bool = False


@dataclass(frozen=True)
class CacheConfig:
    model: FutureDuetConfig  # with wrist.teacher.pretrained_path set when the cache holds teacher latents
    data: str
    out: str
    workers: int = 1
    episodes_per_shard: int = 4
    batch_size: int = 16
    threads: int | None = None
    progress: bool = False


@dataclass(frozen=True)
class ReportConfig:
    run: str  # a `train` output directory
    eval: str  # an `eval` output directory
    out: str  # the report file
    title: str
    intro: str = ""
    stages_s: tuple[tuple[str, float], ...] = ()  # wall time per stage, in order


# ---------------------------------------------------------------------------------- the rule
def _marker(out: Path, name: str) -> Path:
    return out / f".stage-{name}.json"


def run_id(out: str | Path | None, name: str) -> str | None:
    """The run id of a finished stage in `out` (None: not finished there, or made outside the pipeline)."""
    if out is None:
        return None
    m = _marker(Path(out), name)
    return json.loads(m.read_text()).get("run_id") if m.is_file() else None


def _plain(obj):
    if dataclasses.is_dataclass(obj):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.name not in VOLATILE}
    if isinstance(obj, (list, tuple)):
        return [_plain(x) for x in obj]
    if isinstance(obj, dict):
        return {k: _plain(v) for k, v in obj.items()}
    return obj


def _stage(name: str, out: Callable, key: Callable):
    """Give a stage function the skip/resume rule of the module docstring."""

    def wrap(fn):
        def run(cfg) -> dict[str, Path]:
            d = Path(out(cfg))
            k = json.loads(json.dumps(key(cfg), default=str))
            m = _marker(d, name)
            if m.is_file():
                saved = json.loads(m.read_text())
                if saved.get("key") == k:
                    print(f"{name}: done in {d} (skipped)", flush=True)
                    return {n: Path(p) for n, p in saved["outputs"].items()}
            outputs = fn(cfg)
            d.mkdir(parents=True, exist_ok=True)
            write_json_atomic(m, {"stage": name, "key": k, "run_id": uuid.uuid4().hex,  # a killed stage never looks finished
                                  "outputs": {n: str(p) for n, p in outputs.items()}})
            return outputs

        run.__name__, run.__doc__, run.stage = fn.__name__, fn.__doc__, name
        return run

    return wrap


# ---------------------------------------------------------------------------------- stages
@_stage("demos", out=lambda c: c.out, key=lambda c: _plain(c))
def demos(cfg: DemoConfig) -> dict[str, Path]:
    """Scripted-expert demos as a LeRobot dataset, with oracle targets and norm_stats.json."""
    from futureduet.sim.demos import run_demos

    run_demos(cfg)
    out = Path(cfg.out)
    return {"data": out, "norm_stats": out / "meta" / "norm_stats.json"}


def _stats_out(c: StatsConfig) -> Path:
    from futureduet.data.stats import default_stats_path

    return Path(c.out) if c.out else default_stats_path(c.data)


@_stage("stats", out=lambda c: _stats_out(c).parent,
        key=lambda c: {**_plain(dataclasses.replace(c, model=None)), "data_run": run_id(c.data, "demos"),
                       "keys": [c.model.action_key, c.model.state_key] if c.model else None})
def stats(cfg: StatsConfig) -> dict[str, Path]:
    """Recompute normalisation statistics (e.g. with other modes than the dataset writer's zscore)."""
    from futureduet.data.stats import dataset_stats

    keys = {"action_key": cfg.model.action_key, "state_key": cfg.model.state_key} if cfg.model else {}
    norm, bad = dataset_stats(cfg.data, action_mode=cfg.action_mode, state_mode=cfg.state_mode,
                              skip_bad=cfg.skip_bad, **keys)
    for b in bad:
        print(f"skipped {b}", file=sys.stderr)
    return {"norm_stats": norm.save(_stats_out(cfg))}


@_stage("teacher", out=lambda c: c.out,
        key=lambda c: {**_plain(dataclasses.replace(c, model=None)),
                       "teacher": _plain(dataclasses.replace(c.model.wrist.teacher, pretrained_path=None)),
                       "data_runs": [run_id(d, "demos") for d in c.data]})
def teacher(cfg: TeacherConfig) -> dict[str, Path]:
    """Pretrain the embedded V-JEPA-style wrist teacher."""
    from futureduet.targets.teacher_pretrain import pretrain_teacher

    pretrain_teacher(cfg.model, list(cfg.data), cfg.out, cfg, progress=cfg.progress)
    return {"teacher": Path(cfg.out)}


def _cache_key(c: CacheConfig) -> dict:
    from futureduet.targets.build import config_fingerprint

    return {"fingerprint": config_fingerprint(c.model), "data": str(Path(c.data).resolve()),
            "episodes_per_shard": c.episodes_per_shard, "data_run": run_id(c.data, "demos"),
            "teacher_run": run_id(c.model.wrist.teacher.pretrained_path, "teacher")}


@_stage("cache", out=lambda c: c.out, key=_cache_key)
def cache(cfg: CacheConfig) -> dict[str, Path]:
    """Offline target cache (finished shards of an interrupted build are kept)."""
    from futureduet.targets.build import build_cache

    if cfg.threads:
        import torch

        torch.set_num_threads(cfg.threads)
    build_cache(cfg.model, cfg.data, cfg.out, episodes_per_shard=cfg.episodes_per_shard, workers=cfg.workers,
                batch_size=cfg.batch_size, rank=0, world=1, progress=cfg.progress)
    return {"cache": Path(cfg.out)}


@_stage("train", out=lambda c: c.out,
        key=lambda c: {**_plain(c), "data_run": run_id(c.data, "demos"), "cache_run": run_id(c.cache, "cache")})
def train(cfg: TrainConfig) -> dict[str, Path]:
    """Train (continuing the newest checkpoint in OUT if there is one) and export OUT/deployed."""
    import torch

    from futureduet.training.checkpointing import latest_checkpoint
    from futureduet.training.cli import default_threads
    from futureduet.training.trainer import train as run_training

    run = Path(cfg.out)
    cfg = dataclasses.replace(cfg, resume=latest_checkpoint(run / "checkpoints") is not None)
    threads = cfg.threads if cfg.threads is not None else default_threads(cfg)
    if threads:
        torch.set_num_threads(threads)
    code = run_training(cfg)
    if code:
        raise StageError("train", code)
    return {"run": run, "deployed": run / "deployed"}


def _policy_run(policy: str) -> str | None:
    p = Path(policy)
    return run_id(p.parent, "train") if p.is_dir() else None


@_stage("eval", out=lambda c: c.out, key=lambda c: {**_plain(c), "policy_run": _policy_run(c.policy)})
def evaluate(cfg: EvalConfig) -> dict[str, Path]:
    """Closed-loop evaluation on an embedded suite (finished episodes of an interrupted run are kept)."""
    from futureduet.eval.sim_eval import run_eval

    run_eval(cfg)
    out = Path(cfg.out)
    return {"eval": out, "results": out / "results.json"}


def report(cfg: ReportConfig) -> dict[str, Path]:
    """Loss curves, stage times, success table and rollout links of one training (always rewritten)."""
    from futureduet.training.observe import read_metrics

    run, eval_dir, out = Path(cfg.run), Path(cfg.eval), Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    plot = out.parent / "losses.png"
    plot_losses(run, plot, cfg.title)
    summary = json.loads((eval_dir / "results.json").read_text())
    rows = [r for r in read_metrics(run) if "act" in r]
    tenth = max(len(rows) // 10, 1)
    first, last = rows[:tenth], rows[-tenth:]
    sps = [r["samples_per_s"] for r in rows if "samples_per_s" in r]
    videos = [str(Path(os.path.relpath(eval_dir, out.parent)) / v) for v in summary.get("videos", [])]
    total = sum(s for _, s in cfg.stages_s)
    lines = [f"# {cfg.title}", "", cfg.intro, "", "## Stages (wall time)", "", "| stage | minutes |", "|---|---:|",
             *[f"| {k} | {v / 60:.1f} |" for k, v in cfg.stages_s], f"| **total** | **{total / 60:.1f}** |", "",
             "## Training", "", f"![losses]({plot.name})", ""]
    if rows:
        mean = lambda rs: sum(r["act"] for r in rs) / len(rs)
        lines.append(f"Action loss {mean(first):.3f} (first 10% of steps) -> {mean(last):.3f} (last 10%)"
                     + (f"; median throughput {sorted(sps)[len(sps) // 2]:.1f} samples/s." if sps else "."))
    lines += ["", "## Success", "", (eval_dir / "results.md").read_text().strip(), "", "## Rollouts", "",
              *[f"- [{Path(v).name}]({v})" for v in videos], "",
              f"Deployed checkpoint: `{run / 'deployed'}` (`futureduet serve --checkpoint ...`).", ""]
    out.write_text("\n".join(lines))
    return {"report": out, "losses": plot}


def plot_losses(run: Path, out: Path, title: str) -> None:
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
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)


class Timer:
    """Runs stages in order, prints each with its wall time and keeps the times (for reports)."""

    def __init__(self, log: Path | None = None):
        self.times: dict[str, float] = {}
        self.log, self.t0 = log, time.perf_counter()

    def __call__(self, stage_fn, cfg) -> dict[str, Path]:
        name = getattr(stage_fn, "stage", stage_fn.__name__)
        print(f"\n=== [{len(self.times) + 1}] {name} ===", flush=True)
        t = time.perf_counter()
        try:
            return stage_fn(cfg)
        finally:
            self.times[name] = time.perf_counter() - t
            print(f"=== {name}: {self.times[name] / 60:.1f} min (total {self.total / 60:.1f} min) ===", flush=True)
            if self.log is not None:
                self.log.write_text(json.dumps({"stages_s": self.times, "total_s": self.total}, indent=2))

    @property
    def total(self) -> float:
        return time.perf_counter() - self.t0
