"""`futureduet eval sim`: run a policy on an embedded-benchmark suite and report success.

Policy argument:
* `expert`: the scripted experts (privileged upper bound; also tests the harness);
* a checkpoint directory: `futureduet.policy.Policy.from_pretrained(dir)`, loaded in each worker
  with `any_image_size=True`: the suite renders every camera at one size (`--image-size`, default
  the checkpoint's main image side) and the policy resizes each view to its config size with the
  training rule, as training resized the dataset's frames (e.g. a 96 px main view beside 64 px
  wrist views, both recorded at 96 by `sim demos --image-size 96`);
* `ws://host:port`: an openpi-compatible websocket server (`futureduet serve`).
The policy's metadata (input_spec, action_shape, replan_steps) is checked against the suite at
start; a mismatch fails before any episode runs, naming both shapes.

Output directory::

    DIR/episodes/<task>/seed_<seed>.json   one file per finished episode (resume cache)
    DIR/results.json                       mean_success, pooled, tasks{name: {success, successes,
                                           episodes, ci95}}, task_seeds{name: [seeds]}, ...
    DIR/results.md                         markdown table (episode counts and Wilson intervals)
    DIR/success.png                        bar chart of per-task success
    DIR/videos/<task>_seed<seed>.mp4       a few rollouts, main and wrist views side by side
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Self
from urllib.parse import urlparse

import numpy as np

from futureduet.client import ActionChunkBroker, replan_steps_from
from futureduet.client.broker import check_temporal_ensemble
from futureduet.eval.stats import rate_summary
from futureduet.eval.worker_pool import run_jobs
from futureduet.json_files import read_json_object
from futureduet.sim.suites import EVAL_SEED_BASE, SuiteSpec, get_suite, resolve_run

_CACHE: dict = {}


@dataclass(frozen=True)
class EvalConfig:
    policy: str
    suite: str
    setting: str = "clean"
    episodes: int = 20
    seed: int = EVAL_SEED_BASE
    out: str = "outputs/eval"
    workers: int = 1
    image_size: int | None = None  # square render side of every camera; None: resolve_image_size
    tasks: tuple[str, ...] = ()
    replan_steps: int | None = None  # None: the policy's own metadata["replan_steps"]
    num_steps: int | None = None  # flow (Euler) steps per chunk; None: the checkpoint's config
    temporal_ensemble: float | None = None  # ACT's m: execute the weighted mean of overlapping chunks
    videos: int = 3
    allow_demo_seeds: bool = False
    progress: bool = True
    # Another evaluation's results.json: run exactly its tasks and per-task seeds (a paired comparison).
    seeds_from: str | None = None
    # How a ws:// policy is driven: "exact" (RemotePolicy: control/reset at each episode start and
    # every executed frame sent as observe_only) or "openpi" (openpi-client's WebsocketClientPolicy
    # as openpi's examples use it: one query per replan_steps actions, no extensions).
    client: str = "exact"
    # Checkpoints only: compile each worker's Euler step with inductor (`Policy(compile=True)`).
    # Each worker process pays the compile once (37-39 s measured, cold cache), then its episodes
    # are 15-17% cheaper (docs/performance.md); outputs agree with eager within ~5e-7, not bit for bit.
    compile: bool = False
    # Checkpoints only: run this many episodes of a task at once per worker, their re-planning
    # calls batched into one model call (eval/batched.py); the same seeds and per-episode noise.
    batch: int = 1
    # --workers > 1 or --batch > 1: how many times a pool whose worker died (a native crash) is replaced, its
    # unfinished episodes rerun (eval/worker_pool.py), before the evaluation stops.
    max_worker_restarts: int = 2


# ---- policies -------------------------------------------------------------------------------------
def policy_kind(policy: str) -> str:
    if policy == "expert":
        return "expert"
    if policy.startswith(("ws://", "wss://")):
        return "websocket"
    if Path(policy).is_dir():
        return "checkpoint"
    raise ValueError(f"--policy '{policy}' is neither 'expert', a ws://host:port address, nor an "
                     "existing checkpoint directory")


def _connect(address: str, client: str = "exact"):
    url = urlparse(address)
    if not url.hostname or not url.port:
        raise ValueError(f"websocket address '{address}' must look like ws://host:port")
    try:  # fail fast: the openpi client would otherwise raise deep inside websockets
        socket.create_connection((url.hostname, url.port), timeout=5).close()
    except OSError as e:
        raise ConnectionError(f"cannot reach policy server {address}: {e}") from None
    if client == "openpi":
        # The plain client, exactly as openpi's examples drive a server: it only sends the frames
        # it plans on and never resets; the server's history contract has to cope with that.
        from openpi_client.websocket_client_policy import WebsocketClientPolicy

        return _PlainClient(WebsocketClientPolicy(host=address))
    # RemotePolicy speaks openpi's protocol plus FutureDuet's reset/observe control keys, so the
    # server-side episode history gets every executed frame and restarts with each episode.
    from futureduet.client import RemotePolicy

    return RemotePolicy(address, connect_timeout=10)


class _PlainClient:
    """openpi-client's WebsocketClientPolicy with `metadata` spelled as RemotePolicy spells it.
    No `observe`: the broker then sends only the re-planning frames, as openpi's broker does."""

    def __init__(self, client):
        self._client = client
        self.metadata = dict(client.get_server_metadata())

    def reset(self) -> None:
        self._client.reset()  # a no-op in openpi-client: nothing reaches the server

    def infer(self, obs: dict) -> dict:
        return self._client.infer(obs)


def check_compile(compile: bool, kind: str, policy: str) -> None:
    if compile and kind != "checkpoint":
        raise ValueError(f"--compile compiles a checkpoint's sampling; '{policy}' is a {kind} policy "
                         "(a server takes `futureduet serve --compile`)")


def load_policy(policy: str, env=None, client: str = "exact", num_steps: int | None = None,
                compile: bool = False):
    """Returns (policy object with reset/infer, metadata dict)."""
    kind = policy_kind(policy)
    if num_steps is not None and kind != "checkpoint":
        raise ValueError(f"--num-steps sets a checkpoint's flow steps; '{policy}' is a {kind} policy "
                         "(a server takes `futureduet serve --num-steps`)")
    check_compile(compile, kind, policy)
    if kind == "expert":
        from futureduet.sim.rollout import ExpertPolicy

        return ExpertPolicy(env), {"replan_steps": 1}
    if kind == "websocket":
        client = _connect(policy, client)
        return client, dict(client.metadata)
    import torch

    from futureduet.policy import Policy  # lazy: the task side never needs the model stack

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    pol = Policy.from_pretrained(policy, num_steps=num_steps, compile=compile, any_image_size=True)
    return pol, dict(pol.metadata)


def resolve_image_size(policy: str, meta: dict | None, requested: int | None) -> int:
    """The side the suite renders at: `requested`, else the policy's main image side (a checkpoint's
    config, a server's fixed input spec), else 64 (the expert, a server that takes any size)."""
    if requested is not None:
        if requested < 1:
            raise ValueError(f"--image-size must be >= 1 (got {requested})")
        return int(requested)
    kind = policy_kind(policy)
    if kind == "checkpoint":
        from futureduet.configs.overrides import load_config

        h, w = load_config(policy).main_image_size
    else:
        shape = ((meta or {}).get("input_spec") or {}).get("observation/image", {}).get("shape") or [None, None]
        h, w = shape[0], shape[1]
        if h is None or w is None:
            return 64
    if int(h) != int(w):
        raise ValueError(f"the policy's main image is {h}x{w}; the embedded suites render square images: "
                         "pass --image-size (the views are resized to the policy's sizes)")
    return int(h)


def check_policy_matches(meta: dict, suite: SuiteSpec, image_size: int) -> None:
    """Raise ValueError naming both shapes when the policy cannot run on this suite."""
    problems = []
    spec = meta.get("input_spec") or {}
    env_shapes = {k: [image_size, image_size, 3] for k in suite.image_keys}
    env_shapes["observation/state"] = [suite.state_dim]
    for key, ft in spec.items():
        if ft.get("dtype") == "str" or key == "prompt":
            continue
        if key not in env_shapes:
            problems.append(f"policy needs '{key}' {ft.get('shape')}, suite '{suite.name}' provides "
                            f"{ {k: v for k, v in env_shapes.items()} }")
            continue
        want = ft.get("shape") or []
        have = env_shapes[key]
        if len(want) != len(have) or any(w is not None and w != h for w, h in zip(want, have)):
            problems.append(f"'{key}': policy expects shape {want}, suite '{suite.name}' gives {have}"
                            + (" (see --image-size)" if "image" in key else ""))
    shape = meta.get("action_shape")
    if shape is not None and (len(shape) != 2 or int(shape[1]) != suite.action_dim):
        problems.append(f"policy action_shape {list(shape)}, suite '{suite.name}' needs "
                        f"[H, {suite.action_dim}]")
    if problems:
        raise ValueError("policy does not match the suite:\n  " + "\n  ".join(problems))


# ---- one episode (worker side) ---------------------------------------------------------------------
def _policy_identity(policy: str) -> tuple:
    """A checkpoint directory is identified by its weights file too: training's periodic eval
    re-exports to the same RUN/deployed path at every evaluation."""
    weights = Path(policy) / "model.safetensors"
    if policy_kind(policy) == "checkpoint" and weights.is_file():
        st = weights.stat()
        return policy, st.st_mtime_ns, st.st_size
    return (policy,)


def worker_policy(policy: str, client: str = "exact", num_steps: int | None = None, compile: bool = False):
    """One connection / model per worker process, reused across that policy's episodes. With
    --workers 1 the episodes run in the calling process, which may evaluate several policies one
    after another (`futureduet study run`, training's periodic eval), so a policy with another
    identity replaces the cached one."""
    ident = (*_policy_identity(policy), client, num_steps, compile)
    cached = _CACHE.get("policy")
    if cached is None or cached[0] != ident:
        _CACHE.pop("policy", None)  # release the previous model / connection before loading
        _CACHE["policy"] = (ident, *load_policy(policy, client=client, num_steps=num_steps, compile=compile))
    return _CACHE["policy"][1], _CACHE["policy"][2]


def eval_job(cfg_dict: dict, task: str, seed: int, video: bool) -> dict:
    from futureduet.sim.rollout import make_env

    cfg = EvalConfig(**cfg_dict)
    suite = get_suite(cfg.suite)
    key = (task, cfg.setting, cfg.image_size)
    try:
        if key not in _CACHE:
            _CACHE[key] = make_env(suite, suite.task(task), cfg.setting, cfg.image_size)
        env = _CACHE[key]
        if policy_kind(cfg.policy) == "expert":
            policy, meta = load_policy("expert", env)
        else:
            policy, meta = worker_policy(cfg.policy, cfg.client, cfg.num_steps, cfg.compile)
    except Exception as e:  # noqa: BLE001 - one broken episode must not stop the run
        return _error_row(task, seed, e)
    return _episode(cfg, env, policy, meta, task, seed, video)


def eval_batch_job(cfg_dict: dict, task: str, items: list[tuple[int, bool]]) -> list[dict]:
    """`eval_job` for several (seed, video) episodes of one task, `cfg.batch` at a time with
    batched policy calls (eval/batched.py); its rows in `items` order."""
    from futureduet.eval.batched import run_batched, thread_env
    from futureduet.sim.rollout import make_env

    cfg = EvalConfig(**cfg_dict)
    suite = get_suite(cfg.suite)
    try:
        policy, meta = worker_policy(cfg.policy, cfg.client, cfg.num_steps)
    except Exception as e:  # noqa: BLE001
        return [_error_row(task, seed, e) for seed, _ in items]

    def episode(session, item):
        seed, video = item
        try:
            env = thread_env((task, cfg.setting, cfg.image_size),
                             lambda: make_env(suite, suite.task(task), cfg.setting, cfg.image_size))
        except Exception as e:  # noqa: BLE001
            return _error_row(task, seed, e)
        return _episode(cfg, env, session, meta, task, seed, video)

    return run_batched(policy, items, episode, cfg.batch)


def _error_row(task: str, seed: int, e: BaseException) -> dict:
    return {"task": task, "seed": seed, "success": False, "length": 0, "seconds": 0.0,
            "error": f"{type(e).__name__}: {e}"}


def _episode(cfg: EvalConfig, env, policy, meta: dict, task: str, seed: int, video: bool) -> dict:
    """One episode through the broker; its row, also written to OUT/episodes/TASK/seed_N.json."""
    from futureduet.sim.rollout import run_episode

    try:
        replan = replan_steps_from(meta, cfg.replan_steps)  # default: the checkpoint's metadata
        broker = ActionChunkBroker(policy, replan, temporal_ensemble=cfg.temporal_ensemble)
        res = run_episode(env, broker, seed, video=video)
    except Exception as e:  # noqa: BLE001 - one broken episode must not stop the run
        return _error_row(task, seed, e)
    out = res.summary()
    root = Path(cfg.out)
    suite = get_suite(cfg.suite)
    if video and res.video:
        path = root / "videos" / f"{task}_seed{seed}.mp4"
        write_mp4(path, np.stack(res.video), suite.fps)
        out["video"] = str(path.relative_to(root))
    path = episode_path(root, task, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    # Written whole or not at all: a worker killed mid-write must not leave a truncated row that
    # the resume (and the crash recovery of eval/worker_pool.py) would read as finished.
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_text(json.dumps(out))
    os.replace(tmp, path)
    return out


def write_mp4(path: Path, frames: np.ndarray, fps: int) -> None:
    import av

    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1] // 2 * 2, frames.shape[2] // 2 * 2  # yuv420p needs even sizes
    with av.open(str(path), "w") as c:
        s = c.add_stream("libx264", rate=fps)
        s.width, s.height, s.pix_fmt = w, h, "yuv420p"
        for img in frames:
            for p in s.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(img[:h, :w]), format="rgb24")):
                c.mux(p)
        for p in s.encode():
            c.mux(p)


# ---- the harness ----------------------------------------------------------------------------------
def seeds_from_results(path: str | Path, suite: str, tasks: list[str] | None) -> dict[str, list[int]]:
    """The per-task seeds another `eval sim` run used, read from its results.json. Raises
    ValueError when that run was on another suite or another task set than this one asks for."""
    path = Path(path)
    if path.is_dir():
        path = path / "results.json"
    if not path.is_file():
        raise FileNotFoundError(f"--seeds-from {path}: no such results.json")
    other = read_json_object(path, lambda m: ValueError(f"--seeds-from: {m}"))
    if "suite" not in other or "tasks" not in other:
        raise ValueError(f"--seeds-from {path}: not an `eval sim` results.json (no 'suite' / 'tasks')")
    if other["suite"] != suite:
        raise ValueError(f"--seeds-from {path} evaluated suite '{other['suite']}', this run asks for '{suite}'")
    if "task_seeds" in other:
        plan = {t: [int(x) for x in v] for t, v in other["task_seeds"].items()}
    else:  # results.json written before per-task seeds were recorded: one seed range for every task
        first, last = (int(x) for x in other["seeds"])
        plan = {t: list(range(first, last + 1)) for t in other["tasks"]}
    if tasks and sorted(tasks) != sorted(plan):
        raise ValueError(f"--seeds-from {path} evaluated tasks {sorted(plan)}, this run asks for {sorted(tasks)}")
    return plan


def seed_plan(cfg: EvalConfig, suite: SuiteSpec, tasks) -> dict[str, list[int]]:
    """Task name -> the evaluation seeds of its episodes, in order."""
    if cfg.seeds_from:
        wanted = [t.name for t in tasks] if cfg.tasks else list(suite.task_names)
        plan = seeds_from_results(cfg.seeds_from, cfg.suite, wanted)
        plan = {name: plan[name] for name in wanted}
    else:
        plan = {t.name: [cfg.seed + i for i in range(cfg.episodes)] for t in tasks}
    low = min(min(v) for v in plan.values() if v)
    if low < EVAL_SEED_BASE and not cfg.allow_demo_seeds:
        raise ValueError(f"seed {low} overlaps the demo seeds [0, {EVAL_SEED_BASE}); evaluation "
                         f"seeds start at {EVAL_SEED_BASE} (or pass --allow-demo-seeds)")
    return plan


def run_eval(cfg: EvalConfig) -> dict:
    suite, tasks = resolve_run(cfg.suite, cfg.setting, cfg.tasks, cfg.episodes)
    if cfg.client not in ("exact", "openpi"):
        raise ValueError(f"--client '{cfg.client}': expected 'exact' or 'openpi'")
    check_temporal_ensemble(cfg.temporal_ensemble, "--temporal-ensemble")  # before any worker starts
    if cfg.num_steps is not None and cfg.num_steps < 1:  # Policy would read 0 as "the config's"
        raise ValueError(f"--num-steps must be >= 1 (got {cfg.num_steps})")
    kind = policy_kind(cfg.policy)
    if cfg.client == "openpi" and kind != "websocket":
        raise ValueError("--client openpi drives a ws:// server; --policy is not a ws:// address")
    plan = seed_plan(cfg, suite, tasks)
    check_compile(cfg.compile, kind, cfg.policy)
    if cfg.max_worker_restarts < 0:
        raise ValueError(f"--max-worker-restarts must be >= 0 (got {cfg.max_worker_restarts})")
    if cfg.batch < 1:
        raise ValueError(f"--batch must be >= 1 (got {cfg.batch})")
    if cfg.batch > 1 and kind != "checkpoint":
        raise ValueError(f"--batch runs a checkpoint's episodes side by side; '{cfg.policy}' is a {kind} policy")
    if cfg.batch > 1 and cfg.compile:
        raise ValueError("--batch and --compile do not combine (the compiled step is built for one batch "
                         "size); choose one")
    meta = None
    if kind != "expert":  # check the policy once here (eager: compiling is lazy), before any worker starts
        pol, meta = load_policy(cfg.policy, client=cfg.client, num_steps=cfg.num_steps)
        del pol
    cfg = replace(cfg, image_size=resolve_image_size(cfg.policy, meta, cfg.image_size))
    if meta is not None:
        check_policy_matches(meta, suite, cfg.image_size)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    check_resume_settings(out, cfg)
    jobs, results = [], []
    for t in tasks:
        for i, seed in enumerate(plan[t.name]):
            row = _finished_row(out, t.name, seed)
            if row is not None:
                results.append(row)
            else:
                video = i == 0 and tasks.index(t) < cfg.videos
                jobs.append((t.name, seed, video))

    from tqdm import tqdm

    bar = tqdm(total=len(jobs) + len(results), initial=len(results), unit="ep", disable=not cfg.progress,
               desc=f"eval {cfg.suite}/{cfg.setting}")
    t0 = time.time()
    cfg_dict = asdict(cfg)
    # One OpenMP thread per worker: several workers x several spin-waiting threads on a small CPU
    # made a 200-step episode take minutes instead of seconds. Spawned workers inherit this.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    restarts = 0  # worker pools restarted after a worker's native crash (eval/worker_pool.py)
    if cfg.batch > 1:
        by_task: dict[str, list[tuple[int, bool]]] = {}
        for task, seed, video in jobs:
            by_task.setdefault(task, []).append((seed, video))
        # Batched episodes render from several threads at once, which has crashed Mesa's software
        # GL driver (swrast_dri.so) twice, with --workers 1 too (bimanual, --batch 8, 2026-12-23):
        # they always run in worker processes, where a crash costs a pool restart and the rerun of
        # the unfinished episodes, not the evaluation.
        if by_task:
            with EpisodeTicker(out, jobs, bar, enabled=cfg.progress) as ticker:
                restarts = run_jobs(eval_batch_job, [(cfg_dict, t, items) for t, items in by_task.items()],
                                    max(1, min(cfg.workers, len(by_task))),
                                    lambda rows: results.extend(_report_one(r, bar, ticker) for r in rows),
                                    remaining=lambda job: _unfinished_batch(job, out, results, bar, ticker),
                                    max_restarts=cfg.max_worker_restarts, warn=bar.write)
    elif cfg.workers > 1 and len(jobs) > 1:
        restarts = run_jobs(eval_job, [(cfg_dict, *j) for j in jobs], cfg.workers,
                            lambda row: results.append(_report_one(row, bar)),
                            remaining=lambda job: _unfinished_episode(job, out, results, bar),
                            max_restarts=cfg.max_worker_restarts, warn=bar.write)
    else:
        for j in jobs:
            results.append(_report_one(eval_job(cfg_dict, *j), bar))
    bar.close()
    elapsed = time.time() - t0
    new_steps = sum(r["length"] for r in results[-len(jobs):]) if jobs else 0
    summary = summarize(cfg, tasks, results, plan)
    summary["throughput"] = {"seconds": round(elapsed, 1), "new_episodes": len(jobs), "env_steps": new_steps,
                             "env_steps_per_s": round(new_steps / max(elapsed, 1e-9), 1),
                             "workers": cfg.workers, "batch": cfg.batch, "worker_restarts": restarts}
    write_reports(out, summary)
    return summary


# What a finished episode depends on besides its task and seed: resuming a directory with any of
# these changed would mix two evaluations in one table. Episodes and seeds may change (extend a run).
RESUME_KEYS = ("policy", "suite", "setting", "image_size", "replan_steps", "num_steps", "temporal_ensemble", "client")


def check_resume_settings(out: Path, cfg: EvalConfig) -> None:
    """Record the settings on the first run of OUT; refuse a resume that changes one of them."""
    path = out / "eval_settings.json"
    now = {k: getattr(cfg, k) for k in RESUME_KEYS}
    if policy_kind(cfg.policy) == "checkpoint":  # the same directory however it is spelt
        now["policy"] = str(Path(cfg.policy).resolve())
    if path.is_file():
        try:
            before = json.loads(path.read_text())
        except (OSError, ValueError) as e:
            raise ValueError(f"{path} is unreadable ({e}); delete it to resume anyway") from None
        changed = [f"{k}: {before.get(k)!r} -> {now[k]!r}" for k in RESUME_KEYS if k in before and before[k] != now[k]]
        if changed:
            raise ValueError(f"{out} holds episodes of another evaluation ({'; '.join(changed)}); "
                             "use a new --out, or the same settings to resume")
    else:
        path.write_text(json.dumps(now, indent=1))


def episode_path(out: Path, task: str, seed: int) -> Path:
    """OUT/episodes/TASK/seed_N.json: one finished episode's row (the resume cache)."""
    return out / "episodes" / task / f"seed_{seed:07d}.json"


def _finished_row(out: Path, task: str, seed: int) -> dict | None:
    """The row of an episode already on disk under OUT (resume, crash recovery), or None."""
    path = episode_path(out, task, seed)
    return json.loads(path.read_text()) if path.is_file() else None


def _unfinished_episode(job: tuple, out: Path, results: list, bar) -> tuple | None:
    """After a worker crash: None if the job's episode reached the disk (its row is reported), else the job."""
    _, task, seed, _ = job
    row = _finished_row(out, task, seed)
    if row is None:
        return job
    results.append(_report_one(row, bar))
    return None


def _unfinished_batch(job: tuple, out: Path, results: list, bar, ticker=None) -> tuple | None:
    """After a worker crash: the batch job's episodes not yet on disk (the others are reported)."""
    cfg_dict, task, items = job
    left = []
    for seed, video in items:
        row = _finished_row(out, task, seed)
        if row is None:
            left.append((seed, video))
        else:
            results.append(_report_one(row, bar, ticker))
    return (cfg_dict, task, left) if left else None


def _report_one(row: dict, bar, ticker: EpisodeTicker | None = None) -> dict:
    if row.get("error"):
        bar.write(f"[{row['task']} seed {row['seed']}] {row['error']}")
    if ticker is None:
        bar.update(1)
    else:  # moves the bar unless the ticker saw the episode's file first
        ticker.count((row["task"], row["seed"]))
    bar.set_postfix(success=row["success"])
    return row


class EpisodeTicker:
    """Moves the progress bar as each pending episode's file reaches the disk. A batched job
    returns its task's rows only when the whole task is done, which with one worker is minutes
    of a still bar; the files appear one by one (written whole, `_episode`), so a thread of the
    calling process looks for them once a second. Each episode moves the bar once, whichever
    sees it first: this thread or the row arriving (`_report_one`)."""

    def __init__(self, out: Path, jobs: list[tuple], bar, *, enabled: bool = True, interval: float = 1.0):
        self._paths = {(task, seed): episode_path(out, task, seed) for task, seed, _ in jobs}
        self._counted: set[tuple[str, int]] = set()
        self._lock = threading.Lock()
        self._bar, self._interval = bar, interval
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._watch, name="eval-progress", daemon=True) if enabled else None

    def __enter__(self) -> Self:
        if self._thread is not None:
            self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()

    def _watch(self) -> None:
        while not self._stop.wait(self._interval):
            self.poll()

    def poll(self) -> None:
        """Counts every pending episode whose file is now on disk."""
        for key, path in self._paths.items():
            if key not in self._counted and path.is_file():
                self.count(key)

    def count(self, key: tuple[str, int]) -> None:
        """Moves the bar for `key` (task, seed), the first time only."""
        with self._lock:
            if key not in self._counted:
                self._counted.add(key)
                self._bar.update(1)


def progress_summary(rows: list[dict]) -> dict:
    """Per progress key (env.progress(), e.g. Meta-World's obj_to_target): the median over all
    episodes and over the failed ones, with their counts; {} for episodes that recorded none."""
    out = {}
    keys = sorted({k for r in rows for k in r.get("progress", {})})
    for k in keys:
        have = [r for r in rows if k in r.get("progress", {})]
        every = [r["progress"][k] for r in have]
        failed = [r["progress"][k] for r in have if not r["success"]]
        out[k] = {"median": round(float(np.median(every)), 5), "episodes": len(every),
                  "median_failed": round(float(np.median(failed)), 5) if failed else None, "failed": len(failed)}
    return out


def summarize(cfg: EvalConfig, tasks, results: list[dict], plan: dict[str, list[int]] | None = None) -> dict:
    """Per-task success with its 95% Wilson interval and episode count; the mean over tasks (each
    task weighted equally) and the pooled rate over every episode with its interval."""
    plan = plan or {t.name: [cfg.seed + i for i in range(cfg.episodes)] for t in tasks}
    per_task = {}
    for t in tasks:
        wanted = set(plan[t.name])
        rows = [r for r in results if r["task"] == t.name and r["seed"] in wanted]
        per_task[t.name] = {
            **rate_summary(r["success"] for r in rows),
            "mean_length": round(float(np.mean([r["length"] for r in rows])), 1) if rows else 0.0,
            "errors": sum(1 for r in rows if r.get("error")),
            "progress": progress_summary(rows),
        }
    pooled = rate_summary(r["success"] for t in tasks for r in results
                          if r["task"] == t.name and r["seed"] in set(plan[t.name]))
    counts = sorted({len(v) for v in plan.values()})
    all_seeds = [s for v in plan.values() for s in v]
    return {
        "mean_success": round(float(np.mean([v["success"] for v in per_task.values()])), 4),
        "pooled": pooled,
        "tasks": per_task,
        "suite": cfg.suite, "setting": cfg.setting, "policy": cfg.policy, "client": cfg.client,
        "seeds": [min(all_seeds), max(all_seeds)],
        "task_seeds": plan,
        "seeds_from": cfg.seeds_from,
        "episodes_per_task": counts[0] if len(counts) == 1 else counts,
        "image_size": cfg.image_size, "replan_steps": cfg.replan_steps, "num_steps": cfg.num_steps,
        "temporal_ensemble": cfg.temporal_ensemble, "compiled_sampling": cfg.compile,
        "videos": sorted(r["video"] for r in results if r.get("video")),
    }


def markdown_table(summary: dict) -> str:
    """Every row names its episode count; rates carry their 95% Wilson interval."""
    # A near miss and a far one both score 0: where episodes recorded the task distance its success
    # test thresholds, the median over the failed ones is a column (older episode files lack it).
    dist = any("obj_to_target" in v.get("progress", {}) for v in summary["tasks"].values())
    extra_head, extra_rule = (" final obj-to-target, failed episodes (median) |", "---:|") if dist else ("", "")
    lines = [f"### {summary['suite']} / {summary['setting']} — policy `{summary['policy']}`", "",
             "| task | success | 95% CI (Wilson) | successes / episodes | mean length |" + extra_head,
             "|---|---:|---:|---:|---:|" + extra_rule]
    for name, v in summary["tasks"].items():
        lo, hi = v["ci95"]
        cell = ""
        if dist:
            d = v.get("progress", {}).get("obj_to_target")
            cell = (f" {d['median_failed']:.3f} ({d['failed']}) |" if d and d["median_failed"] is not None
                    else " - |")
        lines.append(f"| {name} | {v['success']:.2f} | [{lo:.2f}, {hi:.2f}] | {v['successes']}/{v['episodes']} "
                     f"| {v['mean_length']:.0f} |" + cell)
    p = summary["pooled"]
    lo, hi = p["ci95"]
    pad = " |" if dist else ""
    lines.append(f"| **mean over tasks** | **{summary['mean_success']:.2f}** | | | |" + pad)
    lines.append(f"| all episodes pooled | {p['success']:.2f} | [{lo:.2f}, {hi:.2f}] | "
                 f"{p['successes']}/{p['episodes']} | |" + pad)
    seeds = summary["seeds"]
    src = f", seeds from `{summary['seeds_from']}`" if summary.get("seeds_from") else ""
    lines += ["", f"Seeds {seeds[0]}-{seeds[1]}{src}; client `{summary.get('client', 'exact')}`."]
    return "\n".join(lines) + "\n"


def write_reports(out: Path, summary: dict) -> None:
    (out / "results.json").write_text(json.dumps(summary, indent=2))
    (out / "results.md").write_text(markdown_table(summary))
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(summary["tasks"])
    vals = np.array([summary["tasks"][n]["success"] for n in names])
    ci = np.array([summary["tasks"][n]["ci95"] for n in names]).reshape(-1, 2)
    fig, ax = plt.subplots(figsize=(max(4, 0.7 * len(names) + 1.5), 3.2))
    ax.bar(range(len(names)), vals, color="#4c72b0",
           yerr=np.stack([vals - ci[:, 0], ci[:, 1] - vals]).clip(0), capsize=3)
    ax.set_xticks(range(len(names)), names, rotation=40, ha="right", fontsize=8)
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("success")
    ax.set_title(f"{summary['suite']}/{summary['setting']}: mean {summary['mean_success']:.2f}, "
                 f"{summary['pooled']['episodes']} episodes, 95% Wilson bars ({summary['policy']})", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "success.png", dpi=110)
    plt.close(fig)
