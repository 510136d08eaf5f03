"""`futureduet bench latency --config tiny --out FILE.json`: cost of `sample_actions`.

`--config` is a preset, a config.json or a checkpoint directory (e.g. RUN/deployed): a trained
run's own sizes and switches (position features, a finer wrist patch) are timed, and its baseline
is built from the same config. Times, with random weights of the config's sizes (no training
needed for a cost measurement):
- deployed: the FutureDuet inference graph after `deploy()` (no auxiliary part);
- baseline: the unified Fast-WAM-style baseline at the same sizes (views tiled, no wrist pathway);
- training_graph: the FutureDuet model before `deploy()` (its auxiliary parts are present but
  sampling never calls them, so this should equal `deployed`);
- main_only: the baseline without wrist views (the lower bound, for reference).
Each is the median over `--runs` calls after `--warmup` calls, at batch size 1, interleaved in
rounds so that drifting machine load affects all graphs alike. Also records parameter counts,
the model FLOPs of one deployed call, and on a CPU the machine's measured GEMM peaks
(bench/peaks.py) with the MFU against them. With `--dtype bfloat16` the fp32 deployed graph is
timed in the same rounds too (`deployed_fp32_ms`), so the bf16 gain is a ratio of one run; with
`--compile` so are the deployed and baseline graphs after `compile_sampling()`
(`deployed_compiled_ms`, `baseline_compiled_ms`, `compile_s`).

The FutureDuet/baseline ratio is also given per round (`ratio_paired`): both graphs run back to
back in every round, so a load change between rounds scales both alike and cancels in their
quotient, where it does not cancel in a ratio of two medians. Its median and a bootstrap 95%
interval over rounds say whether "<= 1.02" holds at the measured load, not only on a quiet machine.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from pathlib import Path

import torch

import futureduet as fd
from futureduet.configs.overrides import load_config
from futureduet.configs.presets import variant


def _graphs(preset: str) -> dict:
    cfg = load_config(preset)
    if cfg.wrist.pathway != "separate":
        raise SystemExit(f"bench latency: config '{preset}' has no separate wrist pathway; pass a FutureDuet config")
    # The baseline and main-only graphs have no wrist encoder of their own: a heavy-encoder preset's
    # `wrist.encoder teacher` is reset (it needs the separate pathway) so every preset has a baseline.
    base = variant(cfg, pathway="unified", wrist_target="rgb", main_targets=("rgb",), wrist_encoder="online",
                   name=f"{preset}/unified-baseline")
    main_only = variant(cfg, pathway="none", wrist_target="none", main_targets=("rgb",), wrist_encoder="online",
                        name=f"{preset}/main-only")
    torch.manual_seed(0)
    training = cfg.create_model().eval()
    return {
        "deployed": (cfg, training.deploy()),
        "baseline": (base, base.create_model().eval()),
        "training_graph": (cfg, training),
        "main_only": (main_only, main_only.create_model().eval()),
    }


def paired_ratio(num: list[float], den: list[float], n_boot: int = 2000, seed: int = 0) -> dict:
    """Median of the per-round quotients num[i] / den[i] and its bootstrap 95% interval (percentile,
    resampling rounds; seeded so a JSON is reproducible from its timings)."""
    if len(num) != len(den) or not num:
        raise ValueError(f"paired_ratio needs two equal-length, non-empty series (got {len(num)} and {len(den)})")
    q = torch.tensor(num, dtype=torch.float64) / torch.tensor(den, dtype=torch.float64)
    g = torch.Generator().manual_seed(seed)
    idx = torch.randint(len(q), (n_boot, len(q)), generator=g)
    boot = q[idx].median(dim=1).values
    lo, hi = torch.quantile(boot, torch.tensor([0.025, 0.975], dtype=torch.float64)).tolist()
    return {"median": float(q.median()), "ci95": [lo, hi], "rounds": len(q)}


def _to(model, obs, device, dtype):
    model = model.to(device=device, dtype=dtype)
    obs = {k: (v.to(device=device, dtype=dtype) if v.is_floating_point() else v.to(device)) for k, v in obs.items()}
    return model, obs


def _count_flops(model, obs, noise, steps) -> int | None:
    import copy

    from torch.utils.flop_counter import FlopCounterMode

    # FlopCounterMode's module tracker hooks autograd, which no_grad sampling of trainable
    # parameters trips over: count on a frozen copy (same ops).
    frozen = copy.deepcopy(model).requires_grad_(False)
    try:
        with FlopCounterMode(display=False) as fc:
            frozen.sample_actions(obs, num_steps=steps, noise=noise)
        return int(fc.get_total_flops())
    except Exception:  # noqa: BLE001 - a kernel the counter cannot see leaves the MFU empty, not the bench
        return None


def run(preset: str, runs: int, warmup: int, steps: int | None, device: str, dtype: torch.dtype,
        probe: bool = True, compile_: bool = False) -> dict:
    import copy

    graphs = _graphs(preset)
    if dtype != torch.float32:
        graphs["deployed_fp32"] = (graphs["deployed"][0], copy.deepcopy(graphs["deployed"][1]))
    if compile_:
        graphs["deployed_compiled"] = (graphs["deployed"][0], copy.deepcopy(graphs["deployed"][1]))
        graphs["baseline_compiled"] = (graphs["baseline"][0], copy.deepcopy(graphs["baseline"][1]))
    prepared = {}
    for name, (cfg, model) in graphs.items():
        dt = torch.float32 if name == "deployed_fp32" else dtype
        model, obs = _to(model, cfg.fake_observation(1), device, dt)
        noise = torch.randn(1, cfg.horizon, cfg.action_dim, device=device, dtype=dt)
        prepared[name] = (model, obs, noise)
    extra = {}
    if compile_:
        extra["compile_s"], extra["compiled_max_abs_diff"] = {}, {}
        for name in ("deployed", "baseline"):
            model, obs, noise = prepared[f"{name}_compiled"]
            model.compile_sampling()
            t0 = time.perf_counter()
            got = model.sample_actions(obs, num_steps=steps, noise=noise)  # compiles
            extra["compile_s"][name] = time.perf_counter() - t0
            ref = prepared[name][0].sample_actions(obs, num_steps=steps, noise=noise)
            extra["compiled_max_abs_diff"][name] = float((got.float() - ref.float()).abs().max())
    load_before = list(os.getloadavg())
    times = {name: [] for name in prepared}
    sync = torch.cuda.synchronize if device.startswith("cuda") else (lambda: None)
    for i in range(warmup + runs):
        for name, (model, obs, noise) in prepared.items():
            sync()
            t0 = time.perf_counter()
            model.sample_actions(obs, num_steps=steps, noise=noise)
            sync()
            if i >= warmup:
                times[name].append((time.perf_counter() - t0) * 1000)
    med = {k: statistics.median(v) for k, v in times.items()}
    cfg = graphs["deployed"][0]
    load_after = list(os.getloadavg())
    flops = _count_flops(*prepared["deployed"], steps)
    achieved = flops / (med["deployed"] / 1e3) / 1e9 if flops else None
    gemm, peak = None, None
    if device == "cpu" and probe:
        from futureduet.bench.peaks import model_gemm_shapes
        from futureduet.bench.peaks import probe as gemm_probe

        model = prepared["deployed"][0]
        gemm = gemm_probe(model_gemm_shapes(model.action_dit, cfg.horizon) + model_gemm_shapes(model.video_dit, 64))
        peak = gemm["peak_gflops"][torch.get_num_threads()]["bf16" if dtype == torch.bfloat16 else "fp32"]
    if "deployed_fp32" in med:
        extra |= {"deployed_fp32_ms": med["deployed_fp32"], "speedup_vs_fp32": med["deployed_fp32"] / med["deployed"]}
    if "deployed_compiled" in med:
        extra |= {"deployed_compiled_ms": med["deployed_compiled"], "baseline_compiled_ms": med["baseline_compiled"],
                  "speedup_compiled": med["deployed"] / med["deployed_compiled"],
                  "ratio_paired_compiled": paired_ratio(times["deployed_compiled"], times["baseline_compiled"])}
    return {
        "preset": preset,
        "device": device if device == "cpu" else torch.cuda.get_device_name(),
        "dtype": str(dtype).removeprefix("torch."),
        "torch_threads": torch.get_num_threads(),
        "cpu": platform.processor() or platform.machine(),
        "num_inference_steps": steps or cfg.num_inference_steps,
        "runs": runs,
        "warmup": warmup,
        "deployed_ms": med["deployed"],
        "baseline_ms": med["baseline"],
        "training_graph_ms": med["training_graph"],
        "main_only_ms": med["main_only"],
        "ratio_deployed_to_baseline": med["deployed"] / med["baseline"],
        "ratio_deployed_to_main_only": med["deployed"] / med["main_only"],
        "ratio_paired": paired_ratio(times["deployed"], times["baseline"]),
        "min_ms": {k: min(v) for k, v in times.items()},
        "p90_ms": {k: sorted(v)[int(0.9 * (len(v) - 1))] for k, v in times.items()},
        "params": {name: model.parameter_counts() for name, (model, _, _) in prepared.items()},
        **extra,
        "flops_per_call": flops, "achieved_gflops": achieved, "peak_gflops": peak,
        "mfu": achieved / peak if achieved and peak else None, "gemm_probe": gemm,
        "loadavg_before": load_before, "loadavg_after": load_after,
    }


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="futureduet bench latency", description=__doc__.split("\n")[0])
    p.add_argument("--config", default=None,
                   help="preset, config.json or checkpoint directory such as RUN/deployed (default tiny)")
    p.add_argument("--preset", default=None, help=argparse.SUPPRESS)  # deprecated: --config, as every command
    p.add_argument("--out", required=True)
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--steps", type=int, default=None, help="Euler steps (default: the preset's)")
    p.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    p.add_argument("--dtype", choices=["float32", "bfloat16"], default="float32")
    p.add_argument(
        "--threads", type=int, default=1,
        help="torch CPU threads (default 1: tiny matmuls gain nothing from more, and spin-waiting threads "
        "make timings swing with machine load)",
    )
    p.add_argument("--no-probe", action="store_true", help="skip the CPU GEMM probe (no MFU)")
    p.add_argument("--compile", action="store_true",
                   help="also time the deployed graph with compile_sampling() (inductor) in the same rounds; "
                   "its compile time and largest difference from eager go in the JSON")
    a = p.parse_args(argv)
    if a.preset is not None:
        print("futureduet bench latency: warning: --preset is deprecated, use --config", file=sys.stderr)
    a.preset = a.config or a.preset or "tiny"
    if a.device == "cpu":
        torch.set_num_threads(a.threads)
    try:
        result = run(a.preset, a.runs, a.warmup, a.steps, a.device, getattr(torch, a.dtype), probe=not a.no_probe,
                     compile_=a.compile)
    except fd.ConfigError as e:
        p.error(str(e))
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    rp = result["ratio_paired"]
    print(
        f"deployed {result['deployed_ms']:.2f} ms | baseline {result['baseline_ms']:.2f} ms | "
        f"training graph {result['training_graph_ms']:.2f} ms | main-only {result['main_only_ms']:.2f} ms | "
        f"ratio deployed/baseline {result['ratio_deployed_to_baseline']:.3f} "
        f"(per round {rp['median']:.3f} [{rp['ci95'][0]:.3f}, {rp['ci95'][1]:.3f}] over {rp['rounds']}) -> {out}"
    )
    return 0
