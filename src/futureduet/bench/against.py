"""`futureduet bench against REV --out FILE.json`: this tree's training step and deployed latency
against git revision REV's, in one process, interleaved.

REV's `src/futureduet` is extracted (`git archive`) into a temporary folder as the package
`futureduet_rev` (its imports rewritten), so both versions load side by side. The same weights
(`load_state_dict`), batch, observation and noise go to both; steps and calls alternate (the order
flips every round), so drifting machine load hits both alike, and the JSON holds the ratios
(REV / this tree: > 1 means this tree is faster) and whether the losses, gradients and sampled
actions are bit-for-bit equal. For revisions from f900798 on (the bench helpers it calls).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[3]


def snapshot(rev: str, dest: Path, name: str = "futureduet_rev") -> Path:
    """REV's package as `name` under dest (importable with dest on sys.path)."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "src/futureduet"], capture_output=True, check=True)
    subprocess.run(["tar", "-x", "-C", str(dest)], input=tar.stdout, check=True)
    pkg = dest / name
    (dest / "src" / "futureduet").rename(pkg)
    for f in pkg.rglob("*.py"):
        s = f.read_text()
        s = re.sub(r"\bfutureduet\.", f"{name}.", s)
        s = re.sub(r"^(\s*)(from|import) futureduet\b", rf"\1\2 {name}", s, flags=re.MULTILINE)
        f.write_text(s)
    return pkg


def _train(pkgs: dict, config: str, steps: int, batch_size: int) -> dict:
    arms = {}
    for side, pkg in pkgs.items():
        tb = importlib.import_module(f"{pkg}.bench.train_bench")
        a = tb._parser().parse_args(["--out", "/dev/null", "--config", config, "--mixed-precision", "no"])
        a.overrides = {}
        arms[side] = tb._arm(importlib.import_module(pkg).get_config(config), a, None, torch.device("cpu"), "no", False)
    arms["this"]["model"].load_state_dict(arms["rev"]["model"].state_dict())
    batch = importlib.import_module(pkgs["this"]).get_config(config).fake_batch(batch_size, seed=0)
    out = {side: arm["wrapper"](batch, generator=torch.Generator().manual_seed(0)) for side, arm in arms.items()}
    for o in out.values():
        o["total"].backward()
    grads = {side: [p.grad for p in arm["model"].parameters()] for side, arm in arms.items()}
    equal_grads = all((a is None and b is None) or (a is not None and b is not None and torch.equal(a, b))
                      for a, b in zip(grads["rev"], grads["this"]))
    equal_losses = all(torch.equal(out["rev"][k], out["this"][k]) for k in out["rev"])
    for arm in arms.values():
        arm["optimizer"].zero_grad(set_to_none=True)
    times = {side: [] for side in arms}
    for i in range(2 + steps):
        for side in (("rev", "this") if i % 2 == 0 else ("this", "rev")):
            t = time.perf_counter()
            arms[side]["step"](batch, i)
            if i >= 2:
                times[side].append(time.perf_counter() - t)
    med = {side: statistics.median(v) for side, v in times.items()}
    return {"config": config, "batch_size": batch_size, "steps": steps, "rev_ms": med["rev"] * 1e3,
            "this_ms": med["this"] * 1e3, "rev_over_this": med["rev"] / med["this"],
            "losses_bitwise_equal": equal_losses, "grads_bitwise_equal": equal_grads}


def _latency(pkgs: dict, config: str, runs: int) -> dict:
    graphs = {side: importlib.import_module(f"{pkg}.bench.latency")._graphs(config) for side, pkg in pkgs.items()}
    prepared, equal = {}, {}
    for name in ("deployed", "baseline"):
        (_, m_rev), (cfg, m_this) = graphs["rev"][name], graphs["this"][name]
        m_this.load_state_dict(m_rev.state_dict())
        obs = cfg.fake_observation(1)
        noise = torch.randn(1, cfg.horizon, cfg.action_dim, generator=torch.Generator().manual_seed(0))
        equal[name] = torch.equal(m_rev.sample_actions(obs, noise=noise), m_this.sample_actions(obs, noise=noise))
        prepared[(name, "rev")], prepared[(name, "this")] = (m_rev, obs, noise), (m_this, obs, noise)
    times = {k: [] for k in prepared}
    order = list(prepared)
    for i in range(3 + runs):
        for k in (order if i % 2 == 0 else order[::-1]):
            m, obs, noise = prepared[k]
            t = time.perf_counter()
            m.sample_actions(obs, noise=noise)
            if i >= 3:
                times[k].append((time.perf_counter() - t) * 1e3)
    med = {k: statistics.median(v) for k, v in times.items()}
    out = {"config": config, "runs": runs}
    for name in ("deployed", "baseline"):
        out[name] = {"rev_ms": med[(name, "rev")], "this_ms": med[(name, "this")],
                     "rev_over_this": med[(name, "rev")] / med[(name, "this")], "bitwise_equal": equal[name]}
    out["deployed_over_baseline"] = {side: med[("deployed", side)] / med[("baseline", side)] for side in ("rev", "this")}
    return out


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="futureduet bench against", description=__doc__.split("\n")[0])
    p.add_argument("rev", help="git revision to compare this tree with (e.g. HEAD~3, a commit)")
    p.add_argument("--out", required=True)
    p.add_argument("--config", default="tiny")
    p.add_argument("--train-steps", type=int, default=20, help="timed training steps per side (0: skip)")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--latency-runs", type=int, default=40, help="timed sample_actions calls per graph (0: skip)")
    p.add_argument("--threads", type=int, default=1)
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    with tempfile.TemporaryDirectory(prefix="bench_against_") as tmp:
        try:
            snapshot(a.rev, Path(tmp))
        except subprocess.CalledProcessError as e:
            print(f"futureduet bench against: cannot extract {a.rev}: {e.stderr.decode(errors='replace').strip()}",
                  file=sys.stderr)
            return 2
        sys.path.insert(0, tmp)
        try:
            pkgs = {"rev": "futureduet_rev", "this": "futureduet"}
            result = {"rev": a.rev, "threads": a.threads, "loadavg_before": list(os.getloadavg())}
            if a.train_steps:
                result["train"] = _train(pkgs, a.config, a.train_steps, a.batch_size)
            if a.latency_runs:
                result["latency"] = _latency(pkgs, a.config, a.latency_runs)
            result["loadavg_after"] = list(os.getloadavg())
        finally:
            sys.path.remove(tmp)
    out = Path(a.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2))
    parts = []
    if "train" in result:
        t = result["train"]
        parts.append(f"train step {t['rev_ms']:.0f} -> {t['this_ms']:.0f} ms ({t['rev_over_this']:.3f}x, "
                     f"bitwise equal: {t['losses_bitwise_equal'] and t['grads_bitwise_equal']})")
    if "latency" in result:
        d = result["latency"]["deployed"]
        parts.append(f"deployed {d['rev_ms']:.1f} -> {d['this_ms']:.1f} ms ({d['rev_over_this']:.3f}x, bitwise equal: "
                     f"{d['bitwise_equal']}), deployed/baseline {result['latency']['deployed_over_baseline']['this']:.3f}")
    print(f"{a.rev} -> this tree: " + "; ".join(parts) + f" -> {out}")
    return 0
