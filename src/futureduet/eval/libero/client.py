"""`futureduet-libero-eval`: run LIBERO suites against a `futureduet serve` policy server.

Runs in the LIBERO venv (`make libero-env`), which has the simulator but no torch:

    # terminal 1 (main venv)
    futureduet serve --checkpoint runs/libero/checkpoint --any-image-size
    # terminal 2 (LIBERO venv)
    MUJOCO_GL=egl .venv-libero/bin/futureduet-libero-eval --server ws://127.0.0.1:8000 \
        --suites libero_spatial libero_object libero_goal libero_10 --trials-per-task 50 \
        --out outputs/libero_eval

The protocol (wait steps, step budgets, image flip, state layout, gripper binarisation, seeds)
is in `protocol.py`. Results follow `futureduet eval sim`'s layout: one JSON per episode under
`episodes/` (a re-run resumes), `results.json` and `results.md` per suite, task and overall.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

from futureduet.client import ActionChunkBroker, fit_observation
from futureduet.eval.libero.protocol import (
    MAX_STEPS,
    NOOP_ACTION,
    SUITES,
    LiberoProtocol,
    check_metadata,
    to_env_action,
    to_policy_observation,
)
from futureduet.json_files import write_json_atomic

log = logging.getLogger("futureduet.libero")


def make_env(suite_name: str, task_id: int, resolution: int, seed: int):
    """(env, task language, initial states) for one LIBERO task (offline assets, no download)."""
    from libero.libero import benchmark, get_libero_path
    from libero.libero.envs import OffScreenRenderEnv

    suites = benchmark.get_benchmark_dict()
    if suite_name not in suites:
        raise ValueError(f"unknown LIBERO suite {suite_name!r}; known: {', '.join(sorted(suites)[:12])}, ...")
    suite = suites[suite_name]()
    if not 0 <= task_id < suite.n_tasks:
        raise ValueError(f"{suite_name} has tasks 0..{suite.n_tasks - 1}, not {task_id}")
    task = suite.get_task(task_id)
    init_states = suite.get_task_init_states(task_id)
    bddl = Path(get_libero_path("bddl_files")) / task.problem_folder / task.bddl_file
    env = OffScreenRenderEnv(bddl_file_name=str(bddl), camera_heights=resolution, camera_widths=resolution)
    env.seed(seed)
    return env, task.language, init_states, suite.n_tasks


def run_episode(
    env,
    init_state,
    prompt: str,
    broker: ActionChunkBroker,
    spec: dict,
    protocol: LiberoProtocol,
    max_steps: int,
) -> dict:
    env.reset()
    obs = env.set_init_state(init_state)
    broker.reset()
    success, steps, t0 = False, 0, time.perf_counter()
    shapes_seen: dict[str, list[int]] = {}
    for t in range(max_steps + protocol.num_steps_wait):
        if t < protocol.num_steps_wait:
            obs, _, done, _ = env.step(list(NOOP_ACTION))
            continue
        element = fit_observation(to_policy_observation(obs, prompt), spec)
        if not shapes_seen:
            shapes_seen = {k: list(v.shape) for k, v in element.items() if isinstance(v, np.ndarray)}
        action = broker.step(element)
        obs, _, done, _ = env.step(to_env_action(action, protocol))
        steps += 1
        if done:
            success = True
            break
    return {
        "success": success,
        "steps": steps,
        "plans": broker.num_plans,
        "wall_s": round(time.perf_counter() - t0, 3),
        "sent_shapes": shapes_seen,
        "last_action_shape": list(np.shape(action)) if steps else None,
    }


def evaluate(policy, protocol: LiberoProtocol, out_dir: Path | None = None) -> dict:
    """Run `protocol` with `policy` (RemotePolicy or anything with infer/observe/reset/metadata).

    Output directory (the layout of `futureduet eval sim`): `episodes/<suite>/task<ID>_trial<K>.json`
    per finished episode (a re-run skips them, so an interrupted evaluation resumes),
    `results.json` and `results.md` re-written after every episode.
    """
    metadata = dict(getattr(policy, "metadata", {}) or {})
    check_metadata(metadata)
    spec = metadata["input_spec"]
    broker = ActionChunkBroker.for_policy(policy, protocol.replan_steps)  # default: the checkpoint's metadata
    replan = broker.replan_steps
    np.random.seed(protocol.seed)
    started = time.time()
    rows: dict[str, list[dict]] = {s: [] for s in protocol.suites}
    header = {
        "benchmark": "libero",
        "policy": {k: metadata.get(k) for k in ("config_name", "checkpoint", "action_shape", "replan_steps")},
        "protocol": {**protocol.to_dict(), "replan_steps": replan},
    }
    for suite_name in protocol.suites:
        tid, n_tasks = 0, None
        ids = list(protocol.task_ids) if protocol.task_ids is not None else None
        while (ids is not None and ids) or (ids is None and (n_tasks is None or tid < n_tasks)):
            if ids is not None:
                tid = ids.pop(0)
            env = None
            try:
                for trial in range(protocol.trials_per_task):
                    path = (
                        out_dir / "episodes" / suite_name / f"task{tid:02d}_trial{trial:03d}.json"
                        if out_dir
                        else None
                    )
                    if path is not None and path.is_file():
                        rows[suite_name].append(json.loads(path.read_text()))
                        continue
                    if env is None:
                        env, language, init_states, n_tasks = make_env(
                            suite_name, tid, protocol.resolution, protocol.seed
                        )
                    ep = run_episode(
                        env,
                        init_states[trial % len(init_states)],
                        language,
                        broker,
                        spec,
                        protocol,
                        protocol.steps_for(suite_name),
                    )
                    ep.update(
                        suite=suite_name,
                        task_id=tid,
                        task=language,
                        trial=trial,
                        init_state=trial % len(init_states),
                    )
                    rows[suite_name].append(ep)
                    log.info(
                        "%s task %d trial %d: %s in %d steps",
                        suite_name,
                        tid,
                        trial,
                        "success" if ep["success"] else "failure",
                        ep["steps"],
                    )
                    if path is not None:
                        write_json_atomic(path, ep, indent=2)
                        _write_reports(out_dir, summarize(header, rows, started))
            finally:
                if env is not None:
                    env.close()
            if n_tasks is None:  # every episode of this task was already on disk
                n_tasks = _num_tasks(suite_name)
            if ids is None:
                tid += 1
    summary = summarize(header, rows, started)
    if out_dir is not None:
        _write_reports(out_dir, summary)
    return summary


def _num_tasks(suite_name: str) -> int:
    from libero.libero import benchmark

    return benchmark.get_benchmark_dict()[suite_name]().n_tasks


def summarize(header: dict, rows: dict[str, list[dict]], started: float) -> dict:
    suites = {}
    for suite_name, eps in rows.items():
        tasks: dict[str, dict] = {}
        for tid in sorted({e["task_id"] for e in eps}):
            mine = [e for e in eps if e["task_id"] == tid]
            tasks[f"{tid}: {mine[0]['task']}"] = {
                "success": round(float(np.mean([e["success"] for e in mine])), 4),
                "episodes": len(mine),
                "mean_length": round(float(np.mean([e["steps"] for e in mine])), 1),
                "errors": 0,
            }
        suites[suite_name] = {
            "mean_success": round(float(np.mean([t["success"] for t in tasks.values()])), 4)
            if tasks
            else None,
            "episodes": len(eps),
            "tasks": tasks,
        }
    done = [v["mean_success"] for v in suites.values() if v["mean_success"] is not None]
    return {
        **header,
        "mean_success": round(float(np.mean(done)), 4) if done else None,
        "suites": suites,
        "wall_s": round(time.time() - started, 1),
    }


def markdown_table(summary: dict) -> str:
    lines = [
        f"### LIBERO — policy `{summary['policy'].get('config_name')}`",
        "",
        "| suite | task | success | episodes | mean length |",
        "|---|---|---:|---:|---:|",
    ]
    for suite_name, res in summary["suites"].items():
        for name, v in res["tasks"].items():
            lines.append(
                f"| {suite_name} | {name} | {v['success']:.2f} | {v['episodes']} | {v['mean_length']:.0f} |"
            )
        if res["mean_success"] is not None:
            lines.append(
                f"| **{suite_name}** | **mean** | **{res['mean_success']:.3f}** | {res['episodes']} | |"
            )
    if summary["mean_success"] is not None:
        lines.append(f"| **average** | | **{summary['mean_success']:.3f}** | | |")
    return "\n".join(lines) + "\n"


def _write_reports(out_dir: Path, summary: dict) -> None:
    write_json_atomic(out_dir / "results.json", summary, indent=2)
    (out_dir / "results.md").write_text(markdown_table(summary))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="futureduet-libero-eval", description=__doc__.split("\n")[0])
    p.add_argument("--server", default="ws://127.0.0.1:8000", help="policy server URL")
    p.add_argument("--api-key", default=os.environ.get("FUTUREDUET_API_KEY"))
    p.add_argument("--suites", nargs="+", default=list(SUITES), help=f"default: {' '.join(SUITES)}")
    p.add_argument("--task-ids", type=int, nargs="+", default=None, help="default: every task")
    p.add_argument("--trials-per-task", type=int, default=50)
    p.add_argument("--num-steps-wait", type=int, default=30)
    p.add_argument("--replan-steps", type=int, default=None, help="default: the server's metadata")
    p.add_argument("--resolution", type=int, default=256)
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--max-steps", type=int, default=None, help="cap every suite's step budget (smoke tests)")
    p.add_argument("--no-binarize-gripper", action="store_true")
    p.add_argument("--out", type=Path, default=Path("outputs/libero_eval"), help="output directory")
    p.add_argument("--log-level", default="INFO")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(list(sys.argv[1:] if argv is None else argv))
    logging.basicConfig(
        level=args.log_level.upper(), format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    unknown = [s for s in args.suites if s not in MAX_STEPS]
    if unknown and args.max_steps is None:
        print(f"futureduet-libero-eval: no step budget for {unknown}; pass --max-steps", file=sys.stderr)
        return 2
    try:
        from futureduet.client import RemotePolicy

        policy = RemotePolicy(args.server, api_key=args.api_key, connect_timeout=120)
    except Exception as e:  # noqa: BLE001 - refused, 401, bad URL: one clear line instead
        print(
            f"futureduet-libero-eval: cannot reach the policy server at {args.server}: {e}", file=sys.stderr
        )
        return 2
    protocol = LiberoProtocol(
        suites=tuple(args.suites),
        trials_per_task=args.trials_per_task,
        num_steps_wait=args.num_steps_wait,
        replan_steps=args.replan_steps,
        resolution=args.resolution,
        seed=args.seed,
        binarize_gripper=not args.no_binarize_gripper,
        task_ids=tuple(args.task_ids) if args.task_ids else None,
        max_steps_override=args.max_steps,
    )
    try:
        results = evaluate(policy, protocol, args.out)
    except ValueError as e:
        print(f"futureduet-libero-eval: {e}", file=sys.stderr)
        return 2
    finally:
        policy.close()
    for suite, res in results["suites"].items():
        print(f"{suite}: mean success {res['mean_success']} over {res['episodes']} episodes")
    print(f"average success: {results['mean_success']}  (reports: {args.out}/results.json, results.md)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
