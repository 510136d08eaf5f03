"""The machine's own matmul ceiling, measured: a short GEMM probe for MFU on a CPU.

A CPU has no data-sheet number that a tiny model can reach (AMX tiles, AVX-512 width and clock
all depend on the shapes), so `bench train` and `bench latency` measure it: fp32 and bf16 GEMMs
at the shapes the model's own linear layers use (tokens x width) plus square reference sizes,
at each thread count asked for. The peak of a precision is the best GFLOP/s over those shapes;
MFU = achieved model FLOP/s / that peak. Also: which CPU features the probe saw (AMX, AVX512-BF16).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import torch

SQUARE_SIZES = (256, 512, 1024)


def cpu_flags() -> set[str]:
    """The CPU's feature flags from /proc/cpuinfo (empty where there is none, e.g. macOS)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def cpu_bf16_native() -> str | None:
    """'amx' / 'avx512_bf16' when the CPU computes bf16 matmuls natively (where bf16 autocast can
    pay), else None: elsewhere bf16 is emulated through fp32 and only costs conversions."""
    cap = torch.backends.cpu.get_cpu_capability()  # e.g. 'AVX512', 'AVX2', 'DEFAULT'
    flags = cpu_flags()
    if "amx_bf16" in flags:
        return "amx"
    if "avx512_bf16" in flags and cap.startswith("AVX512"):
        return "avx512_bf16"
    return None


def gemm_gflops(m: int, k: int, n: int, dtype: torch.dtype, min_time_s: float = 0.05) -> float:
    """Sustained GFLOP/s of an (m, k) @ (k, n) matmul on the CPU (best of 3 timed batches)."""
    g = torch.Generator().manual_seed(0)
    a = torch.randn(m, k, generator=g).to(dtype)
    b = torch.randn(k, n, generator=g).to(dtype)
    out = torch.empty(m, n, dtype=dtype)
    for _ in range(3):  # oneDNN builds its kernel on the first calls
        torch.mm(a, b, out=out)
    reps = 1
    while True:
        t = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b, out=out)
        dt = time.perf_counter() - t
        if dt >= min_time_s / 3 or reps >= 1 << 16:
            break
        reps *= 4
    best = dt
    for _ in range(2):
        t = time.perf_counter()
        for _ in range(reps):
            torch.mm(a, b, out=out)
        best = min(best, time.perf_counter() - t)
    return 2.0 * m * k * n * reps / best / 1e9


def model_gemm_shapes(model, tokens: int) -> list[tuple[int, int, int]]:
    """(tokens, in, out) of the model's distinct nn.Linear sizes, largest first (at most 4)."""
    sizes = sorted({(mod.in_features, mod.out_features) for mod in model.modules() if isinstance(mod, torch.nn.Linear)},
                   key=lambda s: -s[0] * s[1])
    return [(tokens, i, o) for i, o in sizes[:4]]


def probe(shapes: list[tuple[int, int, int]] = (), threads: tuple[int, ...] | None = None) -> dict:
    """Measured GFLOP/s per thread count and precision at `shapes` plus square sizes, and the peaks.

    Returns {"threads": {n: {"fp32": {"MxKxN": gflops, ...}, "bf16": {...}}}, "peak_gflops": {n:
    {"fp32": best, "bf16": best}}, "bf16_native": ..., "cpu_capability": ..., "loadavg": ...}."""
    before = torch.get_num_threads()
    threads = threads or (before,)
    all_shapes = list(dict.fromkeys([*shapes, *((s, s, s) for s in SQUARE_SIZES)]))
    per, peaks = {}, {}
    try:
        for n in threads:
            torch.set_num_threads(n)
            per[n] = {name: {f"{m}x{k}x{o}": round(gemm_gflops(m, k, o, dt), 1) for m, k, o in all_shapes}
                      for name, dt in (("fp32", torch.float32), ("bf16", torch.bfloat16))}
            peaks[n] = {name: max(v.values()) for name, v in per[n].items()}
    finally:
        torch.set_num_threads(before)
    return {"threads": per, "peak_gflops": peaks, "bf16_native": cpu_bf16_native(),
            "cpu_capability": torch.backends.cpu.get_cpu_capability(), "loadavg": list(os.getloadavg())}
