"""`futureduet bench train --config PRESET --out FILE.json`: cost of one training step.

Random weights and `cfg.fake_batch` (a cost measurement needs neither data nor training), the same
optimiser, autocast and Accelerate engine as `futureduet train`, so the numbers are what a run
pays per step. Reports the median step time over `--steps` steps after `--warmup`, samples/s,
peak memory (CUDA: `max_memory_allocated`; CPU: the process's peak RSS, which includes Python and
torch themselves), parameter counts, and model FLOPs per step counted with
`torch.utils.flop_counter` on one step (matmuls, convolutions and attention; elementwise ops are
left out, as MFU conventions do), giving MFU = FLOPs/step / step time / `--peak-tflops`.

Memory switches for the paper presets (`scripts/gpu_bench.sh` runs them on a CUDA machine):
`--mixed-precision bf16`, `--gradient-checkpointing`, `--optimizer adamw8bit`, and an engine via
`accelerate launch --config_file configs/accelerate/<fsdp|deepspeed_*>.yaml -m futureduet bench train ...`.
`--miniature` shrinks any preset to CPU size keeping its structure (`configs.presets.miniature`).
"""

from __future__ import annotations

import argparse
import contextlib
import itertools
import json
import os
import platform
import resource
import statistics
import sys
import time
from pathlib import Path

import torch

# Dense bf16 peak TFLOP/s per device (vendor data sheets), used when --peak-tflops is not given.
PEAK_TFLOPS = {"H100": 989.0, "H200": 989.0, "A100": 312.0, "L40S": 362.0, "RTX 4090": 165.0, "RTX 5090": 210.0}


def _peak_tflops(device: str, given: float | None) -> float | None:
    if given:
        return given
    if device.startswith("cuda"):
        name = torch.cuda.get_device_name()
        for k, v in PEAK_TFLOPS.items():
            if k in name:
                return v
    return None


def _count_flops(wrapper, batch) -> int | None:
    from torch.utils.flop_counter import FlopCounterMode

    try:
        with FlopCounterMode(display=False) as fc:
            out = wrapper(batch, generator=torch.Generator().manual_seed(0))
            out["total"].backward()
        return int(fc.get_total_flops())
    except Exception as e:  # noqa: BLE001 - some kernels (e.g. fused attention variants) may not be countable
        print(f"bench train: FLOP count unavailable ({type(e).__name__}: {e})", file=sys.stderr)
        return None


def _arm(cfg, a, acc, dev, precision: str, compiled: bool):
    """One model + optimiser + step function. The first arm goes through `acc` exactly as
    `futureduet train` does; the eager-fp32 reference arm (--compare-eager-fp32) is today's plain
    path: the same weights, no autocast, no compile."""
    from futureduet.training.optim import build_optimizer
    from futureduet.training.trainer import LossModule, freeze_frozen_parts

    torch.manual_seed(0)
    model = cfg.create_model()
    frozen = freeze_frozen_parts(model)
    model.gradient_checkpointing = a.gradient_checkpointing
    opt_cfg = argparse.Namespace(lr=1e-4, betas=(0.9, 0.95), weight_decay=0.01, optimizer=a.optimizer)
    wrapper = LossModule(model).train()
    optimizer = build_optimizer(model, opt_cfg)
    if acc is not None:
        wrapper, optimizer = acc.prepare(wrapper, optimizer)
    if compiled:
        wrapper = torch.compile(wrapper, dynamic=False)
    trainable = [p for p in model.parameters() if p.requires_grad]
    autocast = acc.autocast if acc is not None else contextlib.nullcontext
    backward = acc.backward if acc is not None else (lambda loss: loss.backward())
    clip = acc.clip_grad_norm_ if acc is not None else torch.nn.utils.clip_grad_norm_

    def step(batch, i: int) -> None:
        with autocast():
            losses = wrapper(batch, generator=torch.Generator().manual_seed(i))
        backward(losses["total"])
        clip(trainable, 1.0)
        optimizer.step()
        optimizer.zero_grad(set_to_none=True)

    return {"model": model, "wrapper": wrapper, "optimizer": optimizer, "step": step, "frozen": frozen,
            "precision": precision, "compiled": compiled, "autocast": autocast}


def _time_arms(arms: dict, batch, warmup: int, steps: int, sync) -> dict[str, list[float]]:
    """Step times per arm, the arms interleaved step by step so drifting load hits all alike."""
    times = {name: [] for name in arms}
    for i in range(warmup + steps):
        for name, arm in arms.items():
            sync()
            t = time.perf_counter()
            arm["step"](batch, i)
            sync()
            if i >= warmup:
                times[name].append(time.perf_counter() - t)
    return times


def _profile(arm: dict, batch, steps: int, top: int = 20) -> dict:
    """torch.profiler over `steps` steps of one arm: the top ops by self CPU time, each with its share
    of all ops' self time and its calls per step (docs/performance.md records these tables)."""
    from torch.profiler import ProfilerActivity, profile

    acts = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if torch.cuda.is_available() else [])
    with profile(activities=acts) as p:
        for i in range(steps):
            arm["step"](batch, 1000 + i)
    events = p.key_averages()
    total = sum(e.self_cpu_time_total for e in events) or 1
    rows = sorted(events, key=lambda e: -e.self_cpu_time_total)[:top]
    return {"steps": steps, "self_cpu_ms_per_step": total / steps / 1e3,
            "op_calls_per_step": sum(e.count for e in events) / steps,
            "top_ops": [{"op": e.key, "self_cpu_share": e.self_cpu_time_total / total,
                         "calls_per_step": e.count / steps} for e in rows]}


def profile_table(prof: dict) -> str:
    """Markdown table of `_profile`'s top ops."""
    lines = [f"{prof['self_cpu_ms_per_step']:.0f} ms self CPU per step, {prof['op_calls_per_step']:.0f} op calls per step",
             "| op | self CPU share | calls/step |", "|---|---:|---:|"]
    lines += [f"| `{r['op']}` | {r['self_cpu_share']:.1%} | {r['calls_per_step']:.0f} |" for r in prof["top_ops"]]
    return "\n".join(lines)


def _real_loop(cfg, a) -> dict:
    """Step times of the real `futureduet train` loop on --data/--cache (everything a run pays per
    step: loader, logging, digests, EMA, guard), from the gaps between loop iterations; the last
    step (which saves a checkpoint) and --warmup steps are left out."""
    import tempfile

    from futureduet.training.config import TrainConfig
    from futureduet.training.trainer import train

    marks: list[float] = []
    with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
        tc = TrainConfig(model=cfg, data=a.data, cache=a.cache, out=str(Path(tmp) / "run"),
                         steps=a.warmup + a.steps + 1, batch_size=a.batch_size, save_every=10**9,
                         export_deployed=False, progress=False, mixed_precision=a.mixed_precision,
                         num_workers=a.num_workers, seed=0)
        code = train(tc, on_step=lambda s: marks.append(time.perf_counter()))
        if code != 0:
            raise RuntimeError(f"bench train --data: the training loop exited with code {code}")
    gaps = [t1 - t0 for t0, t1 in itertools.pairwise(marks)][a.warmup:]
    return {"step_time_s": statistics.median(gaps), "step_time_s_all": gaps, "num_workers": a.num_workers,
            "samples_per_s": a.batch_size / statistics.median(gaps), "data": a.data, "cache": a.cache}


def _probe_shapes(cfg, model, batch_size: int) -> list[tuple[int, int, int]]:
    from futureduet.bench.peaks import model_gemm_shapes

    lat = cfg.fake_batch(1, seed=0)["video_latents"]
    _, ph, pw = cfg.video.patch_size
    tokens = batch_size * lat.shape[2] * (lat.shape[3] // ph) * (lat.shape[4] // pw)
    return model_gemm_shapes(model.video_dit, tokens)


def run(a) -> dict:
    from accelerate import Accelerator

    from futureduet.configs.overrides import apply_overrides, load_config, with_teacher
    from futureduet.configs.presets import miniature
    from futureduet.training.trainer import resolve_precision

    if (a.data is None) != (a.cache is None):
        raise ValueError("--data and --cache go together (the real loop reads the dataset's target cache)")
    cfg = with_teacher(apply_overrides(load_config(a.config), a.overrides, prog="futureduet bench train"), a.teacher)
    if a.miniature:
        cfg = miniature(cfg)
    cuda_dev = a.device != "cpu" and torch.cuda.is_available()
    mp, mp_why = resolve_precision(a.mixed_precision, cfg, cuda=cuda_dev)
    if int(os.environ.get("WORLD_SIZE", "1")) == 1:
        # Accelerate keeps its precision in a process-wide singleton; a second bench in the same
        # process (tests call main() several times) may ask for another one.
        from accelerate.state import AcceleratorState

        AcceleratorState._reset_state(True)
    acc = Accelerator(mixed_precision=mp, cpu=a.device == "cpu")
    if a.compare_eager_fp32 and acc.num_processes > 1:
        raise ValueError("--compare-eager-fp32 times two arms in one process: run it without accelerate launch")
    if a.compile and acc.num_processes > 1:
        raise ValueError("--compile is for one process")
    if a.data and acc.num_processes > 1:
        raise ValueError("--data times the one-process loop: run it without accelerate launch")
    if acc.distributed_type.value == "DEEPSPEED":
        acc.state.deepspeed_plugin.deepspeed_config["train_micro_batch_size_per_gpu"] = a.batch_size
    dev = acc.device
    arms = {"run": _arm(cfg, a, acc, dev, mp, a.compile)}
    if a.compare_eager_fp32:
        arms["eager_fp32"] = _arm(cfg, a, None, dev, "no", False)
    model = arms["run"]["model"]
    counts = {"total": sum(p.numel() for p in model.parameters()),
              "trainable": sum(p.numel() for p in model.parameters() if p.requires_grad)}
    batch = {k: v.to(dev) for k, v in cfg.fake_batch(a.batch_size, seed=0).items()}
    cuda = dev.type == "cuda"
    sync = torch.cuda.synchronize if cuda else (lambda: None)
    if cuda:
        torch.cuda.reset_peak_memory_stats()
    load_before = list(os.getloadavg())
    t_first = time.perf_counter()
    arms["run"]["step"](batch, 0)  # compile (if any) happens here; its cost is reported, not timed
    first_step_s = time.perf_counter() - t_first
    times = _time_arms(arms, batch, a.warmup, a.steps, sync)
    step_s = statistics.median(times["run"])
    peak = torch.cuda.max_memory_allocated() / 2**30 if cuda else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
    flops = None
    if not a.no_flops:
        ref = arms["run"]
        # FlopCounterMode sees only eager ops: a compiled arm is counted through its eager twin.
        counted = ref["wrapper"] if not a.compile else LossModuleOf(model)
        with ref["autocast"]():
            flops = _count_flops(counted, batch)
        ref["optimizer"].zero_grad(set_to_none=True)
    world = acc.num_processes
    achieved = flops / step_s / 1e12 if flops else None
    probe = None
    if cuda:
        peak_tf, mfu_basis = _peak_tflops(str(dev), a.peak_tflops), "data-sheet bf16 peak"
    elif a.peak_tflops:
        peak_tf, mfu_basis = a.peak_tflops, "--peak-tflops"
    elif a.no_probe:
        peak_tf, mfu_basis = None, None
    else:
        from futureduet.bench.peaks import probe as gemm_probe

        threads = tuple(dict.fromkeys((torch.get_num_threads(), os.cpu_count() or 1)))
        probe = gemm_probe(_probe_shapes(cfg, model, a.batch_size), threads)
        key = "bf16" if mp == "bf16" else "fp32"
        peak_tf = probe["peak_gflops"][torch.get_num_threads()][key] / 1e3
        mfu_basis = f"measured {key} GEMM peak at {torch.get_num_threads()} thread(s) (bench/peaks.py)"
    result = {
        "config": cfg.name, "miniature": a.miniature, "device": str(dev),
        "device_name": torch.cuda.get_device_name() if cuda else platform.processor() or platform.machine(),
        "threads": torch.get_num_threads(), "engine": acc.distributed_type.value, "processes": world,
        "mixed_precision": mp, "mixed_precision_reason": mp_why, "compiled": a.compile,
        "gradient_checkpointing": a.gradient_checkpointing, "optimizer": a.optimizer,
        "batch_size_per_process": a.batch_size, "steps_timed": a.steps, "warmup": a.warmup,
        "first_step_s": first_step_s,
        "step_time_s": step_s, "step_time_s_all": times["run"], "samples_per_s": a.batch_size * world / step_s,
        "peak_memory_gib": peak, "peak_memory_kind": "cuda_max_allocated" if cuda else "process_peak_rss",
        "params": counts, "frozen": arms["run"]["frozen"], "flops_per_step_per_process": flops,
        "achieved_tflops_per_process": achieved, "peak_tflops": peak_tf, "mfu_basis": mfu_basis,
        "mfu": achieved / peak_tf if achieved and peak_tf else None, "gemm_probe": probe,
        "loadavg_before": load_before, "loadavg_after": list(os.getloadavg()),
        "torch": torch.__version__, "python": platform.python_version(),
    }
    if a.compare_eager_fp32:
        ref_s = statistics.median(times["eager_fp32"])
        result["eager_fp32"] = {"step_time_s": ref_s, "step_time_s_all": times["eager_fp32"],
                                "samples_per_s": a.batch_size / ref_s}
        result["speedup_vs_eager_fp32"] = ref_s / step_s
    if a.profile:
        result["profile"] = _profile(arms["run"], batch, a.profile)
        print(profile_table(result["profile"]))
    if a.data:
        del arms, batch
        result["real_loop"] = _real_loop(cfg, a)
        result["real_loop"]["over_fake_batch_step"] = result["real_loop"]["step_time_s"] / step_s
        result["loadavg_after"] = list(os.getloadavg())
    return result


class LossModuleOf(torch.nn.Module):
    """An uncompiled loss forward over `model` (for the FLOP count of a compiled arm)."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, batch, generator=None):
        return self.model.compute_loss(batch, generator=generator)


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="futureduet bench train", description=__doc__.split("\n")[0])
    p.add_argument("--config", default="tiny", help="preset name or config.json")
    p.add_argument("--out", required=True)
    p.add_argument("--miniature", action="store_true", help="CPU-sized copy of the preset (same structure)")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--steps", type=int, default=10)
    p.add_argument("--warmup", type=int, default=2)
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--mixed-precision", choices=["auto", "no", "bf16", "fp16"], default="auto")
    p.add_argument("--gradient-checkpointing", action="store_true")
    p.add_argument("--optimizer", choices=["adamw", "adamw8bit"], default="adamw")
    p.add_argument("--peak-tflops", type=float, default=None, help="device peak for MFU (default: known GPUs)")
    p.add_argument("--no-flops", action="store_true", help="skip the FLOP-counting step")
    p.add_argument("--threads", type=int, default=1,
                   help="torch CPU threads (default 1: see training/cli.py on spin-waiting with tiny models)")
    p.add_argument("--compile", action="store_true", help="torch.compile the loss module (inductor)")
    p.add_argument("--compare-eager-fp32", action="store_true",
                   help="also time today's eager fp32 step, interleaved in this run, and report the speed-up")
    p.add_argument("--data", default=None, help="LeRobot dataset: also time the real training loop on it")
    p.add_argument("--cache", default=None, help="target cache of --data (`futureduet cache`)")
    p.add_argument("--teacher", default=None, help="the wrist teacher the cache was built with (as `train --teacher`)")
    p.add_argument("--num-workers", type=int, default=2, help="loader workers of the real loop (--data)")
    p.add_argument("--no-probe", action="store_true", help="skip the GEMM probe (CPU MFU then stays empty)")
    p.add_argument("--profile", type=int, default=0, metavar="N",
                   help="after timing, torch.profiler over N more steps: top ops by self CPU time in the JSON "
                   "('profile') and printed as a table")
    p.add_argument("--parallel-runs", type=int, default=1, metavar="N",
                   help="N independent bench processes at once (one per core: a study's arms side by side); "
                   "the JSON sums their samples/s")
    return p


def _parallel(a, argv: list[str]) -> int:
    """Run N copies of this bench at once, each its own process, and sum their throughput."""
    import subprocess
    import tempfile

    def without(args: list[str], opt: str, has_value: bool) -> list[str]:
        out, skip = [], False
        for x in args:
            if skip:
                skip = False
            elif x == opt:
                skip = has_value
            elif not x.startswith(opt + "="):
                out.append(x)
        return out

    base = [*without(without(argv, "--parallel-runs", True), "--out", True), "--no-probe"]
    load_before = list(os.getloadavg())
    with tempfile.TemporaryDirectory(prefix="bench_parallel_") as tmp:
        outs = [Path(tmp) / f"run{i}.json" for i in range(a.parallel_runs)]
        procs = [subprocess.Popen([sys.executable, "-m", "futureduet", "bench", "train", *base, "--out", str(o)])
                 for o in outs]
        codes = [p.wait() for p in procs]
        if any(codes):
            print(f"futureduet bench train --parallel-runs: a run failed (exit codes {codes})", file=sys.stderr)
            return max(codes)
        runs = [json.loads(o.read_text()) for o in outs]
    for r in runs:
        r.pop("gemm_probe", None)
    total = sum(r["samples_per_s"] for r in runs)
    result = {**runs[0], "parallel_runs": a.parallel_runs, "samples_per_s": total,
              "step_time_s": statistics.median(r["step_time_s"] for r in runs),
              "per_run": [{"step_time_s": r["step_time_s"], "samples_per_s": r["samples_per_s"]} for r in runs],
              "loadavg_before": load_before, "loadavg_after": list(os.getloadavg()), "mfu": None,
              "mfu_basis": "not computed for parallel runs (one probe per process would disturb the others)"}
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    print(f"{result['config']}: {a.parallel_runs} runs at once, {total:.2f} samples/s in all, median "
          f"{result['step_time_s'] * 1e3:.0f} ms/step -> {out}")
    return 0


def summarize(directory: str | Path) -> str:
    """Markdown table of every bench-train JSON in `directory` (scripts/gpu_bench.sh's summary)."""
    d = Path(directory)
    lines = ["| run | config | engine | precision | ckpt | optimizer | batch | step ms | samples/s | peak GiB | MFU |",
             "|---|---|---|---|---|---|---:|---:|---:|---:|---:|"]
    for f in sorted(d.glob("train_*.json")):
        r = json.loads(f.read_text())
        name = f.stem.removeprefix("train_")
        if "skipped" in r or r.get("oom"):
            lines.append(f"| {name} | {r.get('config', '')} | | | | | | {'OOM' if r.get('oom') else 'skipped'} "
                         f"| | | {r.get('skipped', '')} |")
            continue
        mfu = f"{r['mfu']:.1%}" if r.get("mfu") else "-"
        lines.append(f"| {name} | {r['config']} | {r['engine']} | {r['mixed_precision']} | "
                     f"{'yes' if r['gradient_checkpointing'] else 'no'} | {r['optimizer']} | {r['batch_size_per_process']} | "
                     f"{r['step_time_s'] * 1e3:.0f} | {r['samples_per_s']:.2f} | {r['peak_memory_gib']:.1f} | {mfu} |")
    for f in sorted(d.glob("latency_*.json")):
        r = json.loads(f.read_text())
        if "deployed_ms" in r:
            lines.append(f"\nlatency {f.stem.removeprefix('latency_')}: deployed {r['deployed_ms']:.1f} ms, "
                         f"baseline {r['baseline_ms']:.1f} ms")
    return "\n".join(lines)


def main(argv: list[str]) -> int:
    if argv and argv[0] == "summarize":
        if len(argv) != 2:
            print("usage: futureduet bench train summarize DIR", file=sys.stderr)
            return 2
        print(summarize(argv[1]))
        return 0
    from futureduet.configs import ConfigError
    from futureduet.configs.overrides import split_model_words

    try:  # --model.<field> VALUE: the model grammar of every command (configs/overrides.py)
        overrides, rest = split_model_words(argv, "futureduet bench train")
    except ConfigError as e:
        print(f"futureduet bench train: error: {e}", file=sys.stderr)
        return 2
    a = _parser().parse_args(rest)
    a.overrides = overrides
    if a.parallel_runs > 1:
        return _parallel(a, argv)
    if a.device == "cpu":
        torch.set_num_threads(a.threads)
    try:
        result = run(a)
    except (ConfigError, ValueError, FileNotFoundError) as e:
        print(f"futureduet bench train: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:
        from futureduet.training.faults import MEMORY_SWITCHES, is_oom

        if not is_oom(e):
            raise
        print(f"futureduet bench train: {e}\n\n{MEMORY_SWITCHES}", file=sys.stderr)
        result = {"config": a.config, "oom": True, "error": str(e)[:500]}
        Path(a.out).parent.mkdir(parents=True, exist_ok=True)
        Path(a.out).write_text(json.dumps(result, indent=2))
        return 4
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    mfu = f", MFU {result['mfu']:.1%}" if result["mfu"] else ""
    print(f"{result['config']}: {result['step_time_s'] * 1e3:.0f} ms/step, {result['samples_per_s']:.2f} samples/s, "
          f"peak {result['peak_memory_gib']:.2f} GiB ({result['peak_memory_kind']}){mfu} -> {out}")
    return 0
