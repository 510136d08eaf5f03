"""Run both diagnostics for one or more checkpoints on the same matched queries."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from futureduet.diagnostics.intervention import kv_sensitivity
from futureduet.diagnostics.metric_names import METRIC_NAMES
from futureduet.diagnostics.queries import Query, QuerySource, select_queries
from futureduet.diagnostics.readout import main_view_attention, readout_metrics
from futureduet.diagnostics.regions import TokenGrid, query_regions
from futureduet.eval.stats import Z95

METRICS = tuple(METRIC_NAMES)


@dataclass
class DiagnoseConfig:
    checkpoints: tuple[str, ...]
    data: str
    out: str
    labels: tuple[str, ...] = ()
    queries: int = 48  # the paper's count
    seed: int = 0
    attention_layers: tuple[int, ...] = (-2, -1)  # the paper: the final two joint blocks
    kv_layers: tuple[int, ...] | None = None  # None: every joint block reads the replaced K/V
    draws: int = 4  # size-matched background sets per region and query (intervention)
    min_cover: float = 0.2  # a token belongs to a region if this fraction of it is covered
    num_steps: int | None = None  # Euler steps (default: the checkpoint's)
    intervention: bool = True
    progress: bool = True
    heatmaps: int = 6  # queries drawn in heatmaps.png


def summarize(values: list[float]) -> dict[str, float]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], dtype=np.float64)
    if v.size == 0:
        return {"mean": float("nan"), "std": float("nan"), "sem": float("nan"), "n": 0}
    std = float(v.std(ddof=1)) if v.size > 1 else 0.0
    return {"mean": float(v.mean()), "std": std, "sem": std / math.sqrt(v.size), "n": int(v.size)}


def diagnose_policy(policy, source: QuerySource, queries: list[Query], cfg: DiagnoseConfig,
                    label: str) -> tuple[list[dict], list[np.ndarray]]:
    """Per-query metrics and main-view attention maps of one policy."""
    model = policy.model
    mcfg = policy.config
    grid = TokenGrid.from_config(mcfg)
    rows, maps = [], []
    bar = tqdm(queries, desc=f"diagnose {label}", disable=not cfg.progress, unit="query")
    for q in bar:
        _, obj_mask, robot_map = source.oracle(q)
        regions = query_regions(grid, obj_mask, robot_map, cfg.min_cover)
        inputs = source.model_inputs(policy, q)
        g = torch.Generator().manual_seed(q.seed)
        noise = torch.randn((1, mcfg.horizon, mcfg.action_dim), generator=g).to(inputs["state"].device)
        with torch.inference_mode(), model.capture_attention(cfg.attention_layers) as probe:
            a0 = model.sample_actions(inputs, num_steps=cfg.num_steps, noise=noise)
        attn = main_view_attention(probe.stacked(), grid)
        row = {"episode": q.episode, "frame": q.frame, "task": q.task,
               "object_tokens": int(regions.object.numel()), "robot_tokens": int(regions.robot.numel()),
               "background_tokens": int(regions.background.numel()),
               **readout_metrics(attn, regions, grid)}
        if cfg.intervention:
            with torch.inference_mode():
                row.update(kv_sensitivity(model, inputs, noise, regions, draws=cfg.draws,
                                          rng=np.random.default_rng(q.seed), layers=cfg.kv_layers,
                                          num_steps=cfg.num_steps, baseline=a0))
        rows.append(row)
        maps.append(attn.reshape(grid.main_rows, grid.main_cols))
    return rows, maps


def paired_change(rows: list[dict], ref_rows: list[dict], metric: str) -> dict:
    """Change of `metric` against the reference over the matched queries where both are finite:
    mean of the per-query differences, its standard error and a normal 95% interval. Pairing
    removes the query-to-query spread that both checkpoints share (most of it: the same frames,
    noise and background draws), so the interval is far narrower than one from two means."""
    nan = float("nan")
    # A difference is non-finite where either side is; `summarize` drops those.
    d = summarize([r.get(metric, nan) - b.get(metric, nan) for r, b in zip(rows, ref_rows, strict=True)])
    if d["n"] < 2:  # one pair has no spread to give an interval
        return {"mean": d["mean"], "sem": nan, "ci95": [nan, nan], "n": d["n"], "separated": False}
    lo, hi = d["mean"] - Z95 * d["sem"], d["mean"] + Z95 * d["sem"]
    return {"mean": d["mean"], "sem": d["sem"], "ci95": [lo, hi], "n": d["n"], "separated": lo > 0 or hi < 0}


def aggregate(rows: list[dict]) -> dict:
    groups = {"all": rows, **{t: [r for r in rows if r["task"] == t] for t in sorted({r["task"] for r in rows})}}
    return {g: {m: summarize([r.get(m, float("nan")) for r in sub]) for m in METRICS} for g, sub in groups.items()}


def run_diagnostics(cfg: DiagnoseConfig) -> dict:
    from futureduet.policy import Policy

    if not cfg.checkpoints:
        raise ValueError("give at least one checkpoint")
    if cfg.draws < 1:
        raise ValueError(f"--draws must be >= 1, got {cfg.draws}")
    labels = list(cfg.labels) or [Path(c).name if Path(c).name not in ("deployed", "") else Path(c).parent.name
                                  for c in cfg.checkpoints]
    if len(labels) != len(cfg.checkpoints):
        raise ValueError(f"{len(cfg.checkpoints)} checkpoints but {len(labels)} labels")
    if len(set(labels)) != len(labels):
        labels = [f"{i}:{lab}" for i, lab in enumerate(labels)]
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    queries = select_queries(cfg.data, cfg.queries, seed=cfg.seed)
    source = QuerySource(cfg.data)
    results: dict = {"data": str(Path(cfg.data).resolve()), "queries": [asdict(q) for q in queries],
                     "config": {k: v for k, v in asdict(cfg).items() if k not in ("checkpoints", "labels")},
                     "checkpoints": {}}
    all_maps = {}
    for ckpt, label in zip(cfg.checkpoints, labels):
        policy = Policy.from_pretrained(ckpt, any_image_size=True)
        mcfg = policy.config
        rows, maps = diagnose_policy(policy, source, queries, cfg, label)
        results["checkpoints"][label] = {
            "checkpoint": str(Path(ckpt).resolve()), "config_name": mcfg.name,
            "wrist_pathway": mcfg.wrist.pathway, "main_targets": list(mcfg.main_targets),
            "summary": aggregate(rows), "per_query": rows,
        }
        all_maps[label] = maps
    ref = labels[0]
    results["changes"] = {
        lab: {m: paired_change(results["checkpoints"][lab]["per_query"], results["checkpoints"][ref]["per_query"], m)
              for m in METRICS}
        for lab in labels[1:]
    }
    results["reference"] = ref
    (out / "diagnostics.json").write_text(json.dumps(results, indent=2, allow_nan=True))
    from futureduet.diagnostics.report import write_report

    write_report(results, all_maps, source, queries, out, heatmaps=cfg.heatmaps)
    return results
