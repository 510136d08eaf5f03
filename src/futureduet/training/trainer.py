"""The training loop behind `futureduet train`, on Accelerate (one process, DDP, FSDP or DeepSpeed).

One process: `futureduet train ...`. Several: `accelerate launch --config_file F -m futureduet train ...`
(configs/accelerate/*.yaml); the engine comes from that file, this loop does not change.

Determinism (what makes `--resume` bit-for-bit on CPU): the flow-matching noise and timesteps of
step s on rank r come from a generator seeded with (seed, s, micro-batch, r), the data position is
(epoch, batch) over a (seed, epoch) permutation, and the model is built from `seed` before any
other draw. So a resumed run recomputes exactly what the uninterrupted run would have.

Layout: `train(cfg)` is `Trainer(cfg).fit()`. `Trainer.__init__` does the setup (`_setup`: model,
data stream, optimiser; `_resume`: state from a checkpoint), `fit` owns the exit codes and runs
`_loop`, whose one step is `train_step` (micro-batches in `_accumulate`, clip, NaN guard, optimiser,
EMA, schedule); `_after_step` logs, saves (`save`) and evaluates (`export` + the eval hook) on their
periods, `_finish` does the last save, export, eval and summary. tests/training/test_golden.py pins
the numbers this computes.
"""

from __future__ import annotations

import contextlib
import math
import sys
from dataclasses import dataclass, field
from pathlib import Path

import torch
from torch import nn

from futureduet.training import checkpointing as ck
from futureduet.training.config import TrainConfig, resume_mismatches
from futureduet.training.data import BatchStream, batch_digest
from futureduet.training.ema import EMA
from futureduet.training.faults import MEMORY_SWITCHES, BadStepGuard, NonFiniteLoss, StopRequest, is_oom
from futureduet.training.observe import RunLogger
from futureduet.training.optim import build_optimizer, build_scheduler

EXIT_OK, EXIT_NONFINITE, EXIT_OOM, EXIT_INTERRUPTED = 0, 3, 4, 130


class LossModule(nn.Module):
    """DDP/FSDP only synchronise gradients of calls that go through `forward`, so the model's
    `compute_loss` verb is exposed as this wrapper's forward."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, batch, generator=None):
        return self.model.compute_loss(batch, generator=generator)


def identity_norm_stats(cfg) -> dict:
    """Stats for fake-batch runs (data already 'normalised'): keeps the export servable."""
    def one(d):
        return {"mode": ["identity"] * d, "mean": [0.0] * d, "std": [1.0] * d, "min": [-1.0] * d, "max": [1.0] * d}
    return {"action": one(cfg.action_dim), "state": one(cfg.state_dim)}


def _step_seed(seed: int, step: int, micro: int, rank: int) -> int:
    return (((seed * 1_000_003 + step) * 64 + micro) * 4096 + rank) % (2**62)


def freeze_frozen_parts(model) -> list[str]:
    """The codec and (heavy-encoder variant) the teacher never train, whatever their flags say."""
    names = []
    for name, mod in (("codec", model.codec), ("wrist_encoder.teacher", getattr(model.wrist_encoder, "teacher", None))):
        if mod is not None:
            mod.requires_grad_(False)
            names.append(name)
    return names


# Below this VideoDiT width bf16 autocast does not pay on a CPU even with AMX: the matmuls are a
# small share of a tiny step, and the casts around them plus bf16 attention backward cost more
# than they save (tiny: 2.8x SLOWER in bf16; measured 2026-12-16, f900798, `futureduet bench train`).
CPU_BF16_MIN_WIDTH = 1024


def resolve_precision(requested: str, model_cfg, cuda: bool | None = None) -> tuple[str, str]:
    """(Accelerate mixed_precision, why) for `--mixed-precision requested` on this machine.

    auto: bf16 on a CUDA device that supports it; on a CPU, bf16 where it computes bf16 natively
    (AMX or AVX512-BF16) and the model is wide enough to gain from it; else fp32 ('no')."""
    if requested != "auto":
        return requested, "asked"
    cuda = torch.cuda.is_available() if cuda is None else cuda
    if cuda:
        ok = torch.cuda.is_bf16_supported()
        return ("bf16", "auto: CUDA supports bf16") if ok else ("no", "auto: this CUDA device has no bf16")
    from futureduet.bench.peaks import cpu_bf16_native

    native = cpu_bf16_native()
    if native is None:
        return "no", "auto: this CPU has no native bf16 (AMX / AVX512-BF16)"
    width = model_cfg.video.inner_dim
    if width < CPU_BF16_MIN_WIDTH:
        return "no", f"auto: CPU has {native} but the model is tiny (width {width} < {CPU_BF16_MIN_WIDTH}: bf16 is slower)"
    return "bf16", f"auto: CPU has {native}"


def _mixed_precision(cfg: TrainConfig) -> tuple[str | None, str]:
    import os

    if cfg.mixed_precision == "auto" and os.environ.get("ACCELERATE_MIXED_PRECISION"):
        return None, "from the accelerate config"  # set by `accelerate launch --config_file`
    return resolve_precision(cfg.mixed_precision, cfg.model)


def train(cfg: TrainConfig, on_step=None) -> int:
    """Run (or resume) training; returns an exit code (0 ok, 3 non-finite, 4 OOM, 130 interrupted).

    `on_step(step)`, if given, is called at the top of every loop iteration (`bench train --data`
    times the whole loop with it: data, logging, digests, EMA, guard and saves included)."""
    return Trainer(cfg).fit(on_step=on_step)


@dataclass
class StepResult:
    """What one optimiser step reports to the loop (`Trainer.train_step`)."""

    ok: bool  # the optimiser stepped; False: a non-finite step the guard skipped
    losses: dict[str, float]  # each term's mean over micro-batches and processes
    grad_norm: float  # NaN when not measured (a bad step, or DeepSpeed before its first step)
    lr: float  # the learning rate this step used
    digests: list[str] = field(default_factory=list)  # one per micro-batch (resume checks)


def _accelerator(cfg: TrainConfig):
    """(Accelerator, why this precision) for this process."""
    import os

    from accelerate import Accelerator
    from accelerate.utils import DistributedDataParallelKwargs

    # Several processes without CUDA (gloo on CPU): Accelerate only picks MULTI_CPU when told cpu=True.
    multi_cpu = not torch.cuda.is_available() and int(os.environ.get("WORLD_SIZE", "1")) > 1
    ddp = DistributedDataParallelKwargs(find_unused_parameters=cfg.ddp_find_unused)
    precision, precision_why = _mixed_precision(cfg)
    return Accelerator(mixed_precision=precision, cpu=multi_cpu, kwargs_handlers=[ddp]), precision_why


def _read_resume_point(cfg: TrainConfig, run: Path, main: bool) -> tuple[dict | None, Path | None]:
    """(checkpoint, its folder) to continue with `--resume`, else (None, None); a ResumeError when the
    saved config differs in a field that changes what is computed, or when a fresh run would mix
    with checkpoints already in RUN."""
    if not cfg.resume:
        if ck.latest_checkpoint(run / "checkpoints") is not None:
            raise ck.ResumeError(f"{run} already holds checkpoints: pass --resume to continue it, or choose another --out")
        return None, None
    point = ck.find_resume_point(run)
    resume = ck.read_checkpoint(point)
    saved = TrainConfig.from_dict(resume["train_config"])
    diff = [d for d in resume_mismatches(saved, cfg) if not d.startswith("steps:")]
    if saved.steps != cfg.steps and main:
        print(f"warning: --steps {saved.steps} -> {cfg.steps}: the LR schedule is re-laid over the new total "
              "(the run no longer matches an uninterrupted one)", file=sys.stderr)
    if diff:
        raise ck.ResumeError(f"--resume {run}: the run was started with a different config:\n  - "
                             + "\n  - ".join(diff) + "\n(only steps, stop_at and logging/eval fields may change)")
    return resume, point


class Trainer:
    """One `futureduet train` invocation: `Trainer(cfg)` sets the run up (and resumes it), `fit()`
    runs the steps and ends it.

    Setup order matters for determinism: the model is built right after `torch.manual_seed(seed)`,
    before any other draw (module docstring)."""

    def __init__(self, cfg: TrainConfig):
        from accelerate.utils import DistributedType

        cfg.validate()
        self.cfg = cfg
        self.run = Path(cfg.out)
        self.ckpt_root = self.run / "checkpoints"
        self.acc, self.precision_why = _accelerator(cfg)
        acc = self.acc
        self.rank, self.world, self.main = acc.process_index, acc.num_processes, acc.is_main_process
        self.sharded = acc.distributed_type in (DistributedType.FSDP, DistributedType.DEEPSPEED)
        resume, point = _read_resume_point(cfg, self.run, self.main)
        if self.main:
            ck.clean_stale(self.ckpt_root)
            self.run.mkdir(parents=True, exist_ok=True)
            cfg.save(self.run / "train_config.json")
        self._setup(resume["model"] if resume is not None else None)
        self.step = self.samples_seen = 0
        if resume is not None:
            self._resume(resume, point)
        self.last_saved = self.step
        self.log = RunLogger(self.run, enabled=self.main, start_step=self.step, total_steps=cfg.steps,
                             progress=cfg.progress, tensorboard=cfg.tensorboard, wandb=cfg.wandb,
                             wandb_project=cfg.wandb_project, config=cfg.to_dict())
        self._write_header()

    # ------------------------------------------------------------------ setup and resume
    def _setup(self, model_state: dict | None) -> None:
        """Model (seeded), data stream, optimiser, schedule, EMA and NaN guard, prepared by Accelerate."""
        from accelerate.utils import DistributedType

        cfg, acc = self.cfg, self.acc
        torch.manual_seed(cfg.seed)  # same initial weights on every rank (DDP also broadcasts rank 0's)
        model = cfg.model.create_model()
        self.frozen = freeze_frozen_parts(model)
        model.gradient_checkpointing = cfg.gradient_checkpointing
        self.stream = BatchStream(cfg.model, batch_size=cfg.batch_size, seed=cfg.seed, rank=self.rank,
                                  world=self.world, data=cfg.data, cache=cfg.cache, norm_stats=cfg.norm_stats,
                                  num_workers=cfg.num_workers, fake_pool=cfg.fake_pool,
                                  augment_wrist=cfg.augment_wrist, augment_main=cfg.augment_main)
        stats = self.stream.norm_stats
        model.norm_stats = stats if stats is not None else identity_norm_stats(cfg.model)
        if model_state is not None:
            model.load_state_dict(model_state, strict=True)
        self.model = model
        wrapper = LossModule(model).train()
        optimizer = build_optimizer(model, cfg)
        self.scheduler = build_scheduler(optimizer, cfg)
        self.ema = EMA(model, cfg.ema_decay) if cfg.ema_decay else None
        if acc.distributed_type == DistributedType.DEEPSPEED:
            # We shard the data ourselves, so DeepSpeed cannot read the micro-batch size off a loader.
            acc.state.deepspeed_plugin.deepspeed_config["train_micro_batch_size_per_gpu"] = cfg.batch_size
        self.wrapper, self.optimizer = acc.prepare(wrapper, optimizer)
        self.trainable = [p for p in self.wrapper.parameters() if p.requires_grad]
        self.guard = BadStepGuard(cfg.max_bad_steps)

    def _resume(self, resume: dict, point: Path) -> None:
        """Optimiser, schedule, data position, step counters, guard, RNG and EMA from a checkpoint."""
        st = resume["trainer_state"]
        if not self.sharded:
            self.optimizer.load_state_dict(resume["optimizer"])
        elif (point / "accelerate_state").is_dir():
            self.acc.load_state(str(point / "accelerate_state"))
        self.scheduler.load_state_dict(st["scheduler"])
        self.stream.load_state(st["data"])
        self.step, self.samples_seen = int(st["step"]), int(st["samples_seen"])
        self.guard.consecutive = int(st.get("bad_steps", 0))
        self.guard.total = int(st.get("bad_steps_total", 0))
        ck.restore_rng(resume["rng"], self.rank)
        if self.ema is not None and resume["ema"] is not None:
            self.ema.load_state_dict(resume["ema"])
        if int(st.get("world_size", self.world)) != self.world:
            self.acc.print(f"warning: resuming a {st['world_size']}-process run on {self.world}: the data order changes")

    def _write_header(self) -> None:
        cfg, acc = self.cfg, self.acc
        n_train = sum(p.numel() for p in self.model.parameters() if p.requires_grad)
        self.log.write(
            f"futureduet train: {cfg.model.name}, {n_train / 1e6:.2f}M trainable params (frozen: {', '.join(self.frozen)}), "
            f"{self.world} process(es) x batch {cfg.batch_size} x accum {cfg.grad_accum}, "
            f"{'fake batches' if self.stream.fake else cfg.data}, precision {acc.mixed_precision} ({self.precision_why}), "
            f"engine {acc.distributed_type.value}; steps {self.step}->{cfg.final_step} of {cfg.steps}")

    # ------------------------------------------------------------------ the loop
    def fit(self, on_step=None) -> int:
        """Steps until `final_step`, a stop request or a fault, then the last save, export and eval;
        returns the exit code. Faults end the run with their code (the last checkpoint stays)."""
        try:
            code = self._loop(on_step)
        except NonFiniteLoss as e:
            self.log.write(f"error: {e}")
            self.log.close()
            return EXIT_NONFINITE
        except RuntimeError as e:
            if not is_oom(e):
                raise
            print(f"futureduet train: {e}\n\n{MEMORY_SWITCHES}", file=sys.stderr)
            self.log.close()
            return EXIT_OOM
        except KeyboardInterrupt:  # second Ctrl-C: leave at once, the last checkpoint stays
            self.log.close()
            return EXIT_INTERRUPTED
        return self._finish(code)

    def _loop(self, on_step) -> int:
        cfg = self.cfg
        with StopRequest() as stop:
            while self.step < cfg.final_step:
                if on_step is not None:
                    on_step(self.step)
                if stop.requested:
                    return EXIT_INTERRUPTED
                result = self.train_step(self.step)
                self.step += 1
                self.samples_seen += cfg.batch_size * cfg.grad_accum * self.world
                self._after_step(result)
        return EXIT_OK

    def train_step(self, step: int) -> StepResult:
        """Optimiser step `step`: grad_accum micro-batches forward + backward, gradient clipping, the
        guard's one verdict, then optimiser and EMA (a bad step skips both). The schedule advances
        either way, so the step count is the schedule position."""
        losses, digests, bad = self._accumulate(step)
        gnorm, lr_used = float("nan"), self.scheduler.get_last_lr()[0]
        if not bad:
            # DeepSpeed clips inside its engine (gradient_clipping in the config) and may
            # report no norm before its first step: None is then logged as NaN, not a bad step.
            norm = self.acc.clip_grad_norm_(self.trainable, self.cfg.grad_clip) if self.cfg.grad_clip > 0 else None
            gnorm = float(norm) if norm is not None else float("nan")
            if norm is not None:
                bad = self.guard.non_finite({"grad_norm": gnorm})
        ok = self.guard.record(step + 1, bad)  # one verdict per step, whatever made it bad
        if not ok:
            self.log.write(self.guard.last_message)
        if ok:
            self.optimizer.step()
            if self.ema is not None:
                self.ema.update(self.acc.unwrap_model(self.wrapper).model)
        self.optimizer.zero_grad(set_to_none=True)
        self.scheduler.step()  # a skipped step still advances the schedule: step count == schedule position
        return StepResult(ok=ok, losses=losses, grad_norm=gnorm, lr=lr_used, digests=digests)

    def _accumulate(self, step: int) -> tuple[dict[str, float], list[str], dict]:
        """Forward + backward of every micro-batch of `step`: (mean losses, batch digests, the
        non-finite terms that stopped it, empty if none)."""
        cfg, acc = self.cfg, self.acc
        sums: dict[str, float] = {}
        digests, bad = [], {}
        for micro in range(cfg.grad_accum):
            batch = {k: v.to(acc.device, non_blocking=True) for k, v in self.stream.next(step, micro).items()}
            digests.append(batch_digest(batch))
            gen = torch.Generator().manual_seed(_step_seed(cfg.seed, step, micro, self.rank))
            sync = micro == cfg.grad_accum - 1
            with acc.no_sync(self.wrapper) if not sync and self.world > 1 else contextlib.nullcontext():
                with acc.autocast():
                    losses = self.wrapper(batch, generator=gen)
                # Reduce before backward so every rank takes the same skip decision (a rank
                # that skipped backward alone would hang the others' all-reduce).
                keys = sorted(losses)
                vals = acc.reduce(torch.stack([losses[k].detach().float() for k in keys]), "mean")
                vals = dict(zip(keys, vals.tolist()))
                bad = self.guard.non_finite(vals)
                if bad:
                    break
                acc.backward(losses["total"] / cfg.grad_accum)
            for k, v in vals.items():
                sums[k] = sums.get(k, 0.0) + v / cfg.grad_accum
        return sums, digests, bad

    def _after_step(self, result: StepResult) -> None:
        """Log, save and evaluate when their period falls on the step just taken."""
        cfg, step = self.cfg, self.step
        if result.ok and (step % cfg.log_every == 0 or step == cfg.final_step):
            self._log_step(result)
        # No save inside a streak of skipped steps: the last good checkpoint stays the newest.
        if (step % cfg.save_every == 0 or step == cfg.final_step) and self.guard.consecutive == 0:
            self.save(step)
            self.last_saved = step
        if cfg.eval_every and step % cfg.eval_every == 0 and step != cfg.final_step:
            _periodic_eval(cfg, self.export(), step, self.log)
            self.acc.wait_for_everyone()

    def _log_step(self, result: StepResult) -> None:
        from accelerate.utils import gather_object

        cfg, guard = self.cfg, self.guard
        all_digests = gather_object(result.digests) if self.world > 1 else result.digests
        row = {**result.losses, "lr": result.lr, "grad_norm": result.grad_norm, "epoch": self.stream.epoch,
               "skipped_steps": guard.total, "skipped_share": guard.total / self.step, "data_digest": all_digests}
        self.log.log(self.step, row, samples=cfg.batch_size * cfg.grad_accum * self.world * cfg.log_every)

    def _finish(self, code: int) -> int:
        """The last save (an interrupted run), then on a clean end the export, final eval and summary."""
        cfg = self.cfg
        if self.step > self.last_saved:
            self.save(self.step)
            self.log.write(f"interrupted at step {self.step}: checkpoint saved; continue with --resume")
        if code == EXIT_OK:
            path = self.export()
            if path is not None:
                self.log.write(f"exported deployed model to {path}")
            if cfg.eval_every and self.main and path is not None:
                _periodic_eval(cfg, path, self.step, self.log)
            _write_summary(self.acc, self.run, self.wrapper, self.step, self.main, self.world, self.guard)
        self.acc.wait_for_everyone()
        self.log.close()
        self.acc.end_training()
        return code

    # ------------------------------------------------------------------ save and export
    def save(self, step: int) -> None:
        """Checkpoint `step` (every rank takes part: gathers, and shards on FSDP/DeepSpeed)."""
        from accelerate.utils import gather_object

        acc = self.acc
        state_dict = acc.get_state_dict(self.wrapper) if self.sharded else None
        rng = gather_object([ck.capture_rng()]) if self.world > 1 else [ck.capture_rng()]
        # Sharded engines: every rank writes its optimizer shard through Accelerate's own format into
        # a shared staging folder (multi-node needs a shared filesystem), moved in before the rename.
        shard_dir = self.ckpt_root / f".tmp-shards-step_{step:08d}"
        if self.sharded:
            acc.save_state(str(shard_dir))
            acc.wait_for_everyone()
        if self.main:
            rng_flat = {f"{k}_rank{r}": v for r, d in enumerate(rng) for k, v in d.items()}
            sd = {k.removeprefix("model."): v for k, v in state_dict.items()} if state_dict is not None else None
            path = ck.write_checkpoint(
                self.ckpt_root, step, model=acc.unwrap_model(self.wrapper).model, state_dict=sd,
                optimizer_state={} if self.sharded else self.optimizer.state_dict(),
                trainer_state=self.trainer_state(step), train_config=self.cfg.to_dict(), rng_states=rng_flat,
                ema_state=self.ema.state_dict() if self.ema is not None else None, keep_last=self.cfg.keep_last,
                extra_dirs={"accelerate_state": shard_dir} if self.sharded else None,
            )
            self.log.write(f"saved {path}")
        acc.wait_for_everyone()

    def trainer_state(self, step: int) -> dict:
        """trainer_state.json of a checkpoint at `step`: what `_resume` reads back."""
        return {"step": step, "samples_seen": self.samples_seen, "data": self.stream.state(),
                "scheduler": _json_safe(self.scheduler.state_dict()), "bad_steps": self.guard.consecutive,
                "bad_steps_total": self.guard.total, "world_size": self.world, "epoch": self.stream.epoch}

    def export(self) -> Path | None:
        """RUN/deployed (the EMA weights when kept), on the main process; None where nothing is written."""
        if not (self.main and self.cfg.export_deployed):
            return None
        m = self.acc.unwrap_model(self.wrapper).model
        deployed = self.ema.copy_into(m) if self.ema is not None else m.deploy(inplace=False)
        if self.ema is not None:
            deployed = deployed.deploy(inplace=True)
        return deployed.save_pretrained(self.run / "deployed")


def _periodic_eval(cfg: TrainConfig, policy_dir: Path | None, step: int, log: RunLogger) -> None:
    if policy_dir is None:
        return
    from futureduet.training.eval_hook import evaluate

    summary = evaluate(policy_dir, cfg, step)
    log.log_eval(step, summary)
    log.write(f"step {step}: eval {cfg.eval_suite} success {summary.get('mean_success', float('nan')):.3f}")


def _write_summary(acc, run: Path, wrapper, step: int, main: bool, world: int, guard: BadStepGuard) -> None:
    """Per-rank weight checksums (equal on every rank after DDP), the final step and the skipped steps."""
    import json

    from accelerate.utils import gather_object

    m = acc.unwrap_model(wrapper).model
    with torch.no_grad():
        flat = [p.detach().double().flatten() for p in m.parameters() if p.requires_grad]
        v = torch.cat(flat) if flat else torch.zeros(1, dtype=torch.float64)
        sums = [float(v.sum()), float((v * v).sum()), float((v * torch.arange(v.numel(), dtype=torch.float64)).sum())]
    all_sums = gather_object([sums]) if world > 1 else [sums]
    if main:
        (run / "summary.json").write_text(json.dumps({"step": step, "world_size": world, "rank_param_checksums": all_sums,
                                                       "skipped_steps": guard.total,
                                                       "skipped_share": guard.total / max(step, 1)}))


def _json_safe(obj):
    if isinstance(obj, dict):
        return {k: _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, torch.Tensor):
        return obj.tolist()
    if isinstance(obj, float) and not math.isfinite(obj):
        return str(obj)
    return obj if isinstance(obj, (int, float, str, bool, type(None))) else None
