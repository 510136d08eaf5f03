"""The training loop behind `futureduet train`, on Accelerate (one process, DDP, FSDP or DeepSpeed).

One process: `futureduet train ...`. Several: `accelerate launch --config_file F -m futureduet train ...`
(configs/accelerate/*.yaml); the engine comes from that file, this loop does not change.

Determinism (what makes `--resume` bit-for-bit on CPU): the flow-matching noise and timesteps of
step s on rank r come from a generator seeded with (seed, s, micro-batch, r), the data position is
(epoch, batch) over a (seed, epoch) permutation, and the model is built from `seed` before any
other draw. So a resumed run recomputes exactly what the uninterrupted run would have.
"""

from __future__ import annotations

import math
import sys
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
# than they save (tiny: 2.8x SLOWER in bf16; docs/performance.md has the measurement).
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
    from accelerate import Accelerator
    from accelerate.utils import DistributedType, gather_object

    cfg.validate()
    run = Path(cfg.out)
    ckpt_root = run / "checkpoints"
    import os

    # Several processes without CUDA (gloo on CPU): Accelerate only picks MULTI_CPU when told cpu=True.
    multi_cpu = not torch.cuda.is_available() and int(os.environ.get("WORLD_SIZE", "1")) > 1
    from accelerate.utils import DistributedDataParallelKwargs

    ddp = DistributedDataParallelKwargs(find_unused_parameters=cfg.ddp_find_unused)
    precision, precision_why = _mixed_precision(cfg)
    acc = Accelerator(mixed_precision=precision, cpu=multi_cpu, kwargs_handlers=[ddp])
    rank, world, main = acc.process_index, acc.num_processes, acc.is_main_process
    sharded = acc.distributed_type in (DistributedType.FSDP, DistributedType.DEEPSPEED)

    resume = None
    if cfg.resume:
        point = ck.find_resume_point(run)
        resume = ck.read_checkpoint(point)
        saved = TrainConfig.from_dict(resume["train_config"])
        diff = [d for d in resume_mismatches(saved, cfg) if not d.startswith("steps:")]
        if saved.steps != cfg.steps and acc.is_main_process:
            print(f"warning: --steps {saved.steps} -> {cfg.steps}: the LR schedule is re-laid over the new total "
                  "(the run no longer matches an uninterrupted one)", file=sys.stderr)
        if diff:
            raise ck.ResumeError(f"--resume {run}: the run was started with a different config:\n  - "
                                 + "\n  - ".join(diff) + "\n(only steps, stop_at and logging/eval fields may change)")
    elif ck.latest_checkpoint(ckpt_root) is not None:
        raise ck.ResumeError(f"{run} already holds checkpoints: pass --resume to continue it, or choose another --out")
    if main:
        ck.clean_stale(ckpt_root)
        run.mkdir(parents=True, exist_ok=True)
        cfg.save(run / "train_config.json")

    torch.manual_seed(cfg.seed)  # same initial weights on every rank (DDP also broadcasts rank 0's)
    model = cfg.model.create_model()
    frozen = freeze_frozen_parts(model)
    model.gradient_checkpointing = cfg.gradient_checkpointing
    stream = BatchStream(cfg.model, batch_size=cfg.batch_size, seed=cfg.seed, rank=rank, world=world,
                         data=cfg.data, cache=cfg.cache, norm_stats=cfg.norm_stats, num_workers=cfg.num_workers,
                         fake_pool=cfg.fake_pool)
    model.norm_stats = stream.norm_stats if stream.norm_stats is not None else identity_norm_stats(cfg.model)
    start_step, samples_seen = 0, 0
    if resume is not None:
        ck_model = resume["model"]
        model.load_state_dict(ck_model, strict=True)
    wrapper = LossModule(model).train()
    optimizer = build_optimizer(model, cfg)
    scheduler = build_scheduler(optimizer, cfg)
    ema = EMA(model, cfg.ema_decay) if cfg.ema_decay else None
    if acc.distributed_type == DistributedType.DEEPSPEED:
        # We shard the data ourselves, so DeepSpeed cannot read the micro-batch size off a loader.
        acc.state.deepspeed_plugin.deepspeed_config["train_micro_batch_size_per_gpu"] = cfg.batch_size
    wrapper, optimizer = acc.prepare(wrapper, optimizer)
    guard = BadStepGuard(cfg.max_bad_steps)
    if resume is not None:
        st = resume["trainer_state"]
        if not sharded:
            optimizer.load_state_dict(resume["optimizer"])
        elif (point / "accelerate_state").is_dir():
            acc.load_state(str(point / "accelerate_state"))
        scheduler.load_state_dict(st["scheduler"])
        stream.load_state(st["data"])
        start_step, samples_seen = int(st["step"]), int(st["samples_seen"])
        guard.consecutive = int(st.get("bad_steps", 0))
        guard.total = int(st.get("bad_steps_total", 0))
        ck.restore_rng(resume["rng"], rank)
        if ema is not None and resume["ema"] is not None:
            ema.load_state_dict(resume["ema"])
        if int(st.get("world_size", world)) != world:
            acc.print(f"warning: resuming a {st['world_size']}-process run on {world}: the data order changes")
    del resume

    log = RunLogger(run, enabled=main, start_step=start_step, total_steps=cfg.steps, progress=cfg.progress,
                    tensorboard=cfg.tensorboard, wandb=cfg.wandb, wandb_project=cfg.wandb_project,
                    config=cfg.to_dict())
    n_train = sum(p.numel() for p in model.parameters() if p.requires_grad)
    log.write(f"futureduet train: {cfg.model.name}, {n_train / 1e6:.2f}M trainable params (frozen: {', '.join(frozen)}), "
              f"{world} process(es) x batch {cfg.batch_size} x accum {cfg.grad_accum}, "
              f"{'fake batches' if stream.fake else cfg.data}, precision {acc.mixed_precision} ({precision_why}), "
              f"engine {acc.distributed_type.value}; steps {start_step}->{cfg.final_step} of {cfg.steps}")

    def save(step: int) -> None:
        state_dict = acc.get_state_dict(wrapper) if sharded else None
        rng = gather_object([ck.capture_rng()]) if world > 1 else [ck.capture_rng()]
        # Sharded engines: every rank writes its optimizer shard through Accelerate's own format into
        # a shared staging folder (multi-node needs a shared filesystem), moved in before the rename.
        shard_dir = ckpt_root / f".tmp-shards-step_{step:08d}"
        if sharded:
            acc.save_state(str(shard_dir))
            acc.wait_for_everyone()
        if main:
            trainer_state = {"step": step, "samples_seen": samples_seen, "data": stream.state(),
                             "scheduler": _json_safe(scheduler.state_dict()), "bad_steps": guard.consecutive,
                             "bad_steps_total": guard.total,
                             "world_size": world, "epoch": stream.epoch}
            rng_flat = {f"{k}_rank{r}": v for r, d in enumerate(rng) for k, v in d.items()}
            sd = {k.removeprefix("model."): v for k, v in state_dict.items()} if state_dict is not None else None
            path = ck.write_checkpoint(
                ckpt_root, step, model=acc.unwrap_model(wrapper).model, state_dict=sd,
                optimizer_state={} if sharded else optimizer.state_dict(), trainer_state=trainer_state,
                train_config=cfg.to_dict(), rng_states=rng_flat,
                ema_state=ema.state_dict() if ema is not None else None, keep_last=cfg.keep_last,
                extra_dirs={"accelerate_state": shard_dir} if sharded else None,
            )
            log.write(f"saved {path}")
        acc.wait_for_everyone()

    def export() -> Path | None:
        if not (main and cfg.export_deployed):
            return None
        m = acc.unwrap_model(wrapper).model
        deployed = ema.copy_into(m) if ema is not None else m.deploy(inplace=False)
        if ema is not None:
            deployed = deployed.deploy(inplace=True)
        return deployed.save_pretrained(run / "deployed")

    step, last_saved, code = start_step, start_step, EXIT_OK
    trainable = [p for p in wrapper.parameters() if p.requires_grad]
    try:
        with StopRequest() as stop:
            while step < cfg.final_step:
                if on_step is not None:
                    on_step(step)
                if stop.requested:
                    code = EXIT_INTERRUPTED
                    break
                sums, digests, bad = {}, [], {}
                for micro in range(cfg.grad_accum):
                    batch = {k: v.to(acc.device, non_blocking=True) for k, v in stream.next(step, micro).items()}
                    digests.append(batch_digest(batch))
                    gen = torch.Generator().manual_seed(_step_seed(cfg.seed, step, micro, rank))
                    sync = micro == cfg.grad_accum - 1
                    ctx = acc.no_sync(wrapper) if not sync and world > 1 else _null()
                    with ctx:
                        with acc.autocast():
                            losses = wrapper(batch, generator=gen)
                        # Reduce before backward so every rank takes the same skip decision (a rank
                        # that skipped backward alone would hang the others' all-reduce).
                        keys = sorted(losses)
                        vals = acc.reduce(torch.stack([losses[k].detach().float() for k in keys]), "mean")
                        vals = dict(zip(keys, vals.tolist()))
                        bad = guard.non_finite(vals)
                        if bad:
                            break
                        acc.backward(losses["total"] / cfg.grad_accum)
                    for k, v in vals.items():
                        sums[k] = sums.get(k, 0.0) + v / cfg.grad_accum
                gnorm, lr_used = float("nan"), scheduler.get_last_lr()[0]
                if not bad:
                    # DeepSpeed clips inside its engine (gradient_clipping in the config) and may
                    # report no norm before its first step: None is then logged as NaN, not a bad step.
                    norm = acc.clip_grad_norm_(trainable, cfg.grad_clip) if cfg.grad_clip > 0 else None
                    gnorm = float(norm) if norm is not None else float("nan")
                    if norm is not None:
                        bad = guard.non_finite({"grad_norm": gnorm})
                ok = guard.record(step + 1, bad)  # one verdict per step, whatever made it bad
                if not ok:
                    log.write(guard.last_message)
                if ok:
                    optimizer.step()
                    if ema is not None:
                        ema.update(acc.unwrap_model(wrapper).model)
                optimizer.zero_grad(set_to_none=True)
                scheduler.step()  # a skipped step still advances the schedule: step count == schedule position
                step += 1
                samples_seen += cfg.batch_size * cfg.grad_accum * world
                if ok and (step % cfg.log_every == 0 or step == cfg.final_step):
                    all_digests = gather_object(digests) if world > 1 else digests
                    row = {**sums, "lr": lr_used, "grad_norm": gnorm, "epoch": stream.epoch,
                           "skipped_steps": guard.total, "skipped_share": guard.total / step,
                           "data_digest": all_digests}
                    log.log(step, row, samples=cfg.batch_size * cfg.grad_accum * world * cfg.log_every)
                # No save inside a streak of skipped steps: the last good checkpoint stays the newest.
                if (step % cfg.save_every == 0 or step == cfg.final_step) and guard.consecutive == 0:
                    save(step)
                    last_saved = step
                if cfg.eval_every and step % cfg.eval_every == 0 and step != cfg.final_step:
                    _periodic_eval(cfg, export(), step, log)
                    acc.wait_for_everyone()
    except NonFiniteLoss as e:
        log.write(f"error: {e}")
        log.close()
        return EXIT_NONFINITE
    except RuntimeError as e:
        if is_oom(e):
            print(f"futureduet train: {e}\n\n{MEMORY_SWITCHES}", file=sys.stderr)
            log.close()
            return EXIT_OOM
        raise
    except KeyboardInterrupt:  # second Ctrl-C: leave at once, the last checkpoint stays
        log.close()
        return EXIT_INTERRUPTED
    if step > last_saved:
        save(step)
        log.write(f"interrupted at step {step}: checkpoint saved; continue with --resume")
    if code == EXIT_OK:
        path = export()
        if path is not None:
            log.write(f"exported deployed model to {path}")
        if cfg.eval_every and main and path is not None:
            _periodic_eval(cfg, path, step, log)
        _write_summary(acc, run, wrapper, step, main, world, guard)
    acc.wait_for_everyone()
    log.close()
    acc.end_training()
    return code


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


class _null:
    def __enter__(self):
        return self

    def __exit__(self, *a):
        return False
