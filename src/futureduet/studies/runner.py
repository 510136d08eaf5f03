"""`futureduet study run`: demos -> (teacher) -> per arm and seed: cache -> train -> eval -> table.

Layout of OUT (every stage resumes; re-running the same command continues where it stopped):

    OUT/data/                     expert demos (shared by all arms; or --data DIR)
    OUT/teacher/                  embedded V-JEPA-style teacher (only if an arm needs it)
    OUT/caches/<fingerprint>/     target caches, shared by arms whose cached targets agree
    OUT/arms/<arm>/seed_<s>/      config.json, run/ (training, deployed/), eval/ (results.json),
                                  deployed_cost.json, timings.json, result.json, status.json,
                                  job.log (the job's output when jobs run in parallel)
    OUT/study.json, study.md, study.png   every finished run in OUT under the same conditions,
                                          whichever command ran it (`--arms`, `--seeds`)
    OUT/effects.png               the factorial's main effects (a forest plot)
    OUT/readout/                  with --readout-queries N: `diagnose readout` over the arms

The stages are `futureduet.pipeline`'s, under its one skip/resume rule, so a kill at any point
loses at most the work since the stage's own last save (a training checkpoint, an episode).
Jobs (arm, seed) run `parallel` at once, one process each with one torch thread (the tiny
models gain nothing from a second thread and two arms fill two cores); seed 0 of every arm runs
before seed 1 of any, so a study stopped early still compares all arms. A lock per run directory
keeps two processes off one job, a lock per cache lets arms that share a cache build it once,
and a job process stops when the study process dies (Linux), so a re-run never races an orphan.
Every arm is evaluated on the same evaluation seeds; training seeds vary the initialisation and
the data order.
"""

from __future__ import annotations

import dataclasses
import fcntl
import json
import os
import statistics
import sys
import time
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from multiprocessing import get_context, parent_process
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from futureduet.json_files import read_json_object, write_json_atomic
from futureduet.sim.suites import EVAL_SEED_BASE, get_suite, resolve_run
from futureduet.studies import budget
from futureduet.studies.specs import Arm, get_study, preset_for_suite
from futureduet.training.recipe import TINY_RECIPE, recipe_for


@dataclass(frozen=True)
class StudyConfig:
    study: str
    out: str
    suite: str = "mw-quick"
    setting: str = "randomized"  # the paper's studies use randomized demonstrations and evaluation
    tasks: tuple[str, ...] = ()
    episodes: int = 10  # expert demos per task
    data: str | None = None  # an existing `sim demos` dataset instead of generating one
    teacher: str | None = None  # an existing teacher instead of pretraining one
    teacher_steps: int = 100
    train_steps: int = TINY_RECIPE["steps"]  # the tiny recipe (training/recipe.py)
    batch_size: int = 8
    seeds: tuple[int, ...] = (0,)
    eval_episodes: int = 10
    arms: tuple[str, ...] = ()  # subset of the study's arms (default: all)
    workers: int = 1  # sim worker processes per job
    compile_eval: bool = False  # evaluate with compiled sampling (`eval sim --compile`)
    eval_batch: int = 1  # episodes side by side per evaluation (`eval sim --batch`)
    threads: int = 1  # torch threads per job
    parallel: int = 2  # jobs (arm, seed) at once, one process each
    budget_hours: float | None = None  # fit arms x seeds x evaluation episodes into this wall time
    readout_queries: int = 0  # > 0: run `diagnose readout` on every arm's first-seed checkpoint
    # `--model.<field> VALUE` words applied to the preset under every arm (not the study's switches)
    model_overrides: tuple[str, ...] = ()
    progress: bool = True
    progress_every: float = 60.0  # seconds between progress lines
    dry_run: bool = False


# What the studies' arms vary: an override of these would make every arm the same model.
SWITCH_FIELDS = ("--model.wrist.pathway", "--model.wrist.target", "--model.wrist.encoder", "--model.main-targets",
                 "--model.main_targets")


def _with_overrides(preset: str, words: tuple[str, ...]):
    """The preset with `--model.<field> VALUE` words applied (ValueError on a study switch or a bad word)."""
    from futureduet.configs import ConfigError, get_config
    from futureduet.configs.overrides import apply_overrides

    for w in words:
        if w.split("=", 1)[0] in SWITCH_FIELDS:
            raise ValueError(f"{w.split('=', 1)[0]} is what the study's arms vary (`futureduet study list`); "
                             "choose arms with --arms instead")
    if not words:
        return get_config(preset)
    try:
        return apply_overrides(get_config(preset), list(words), prog="futureduet study run")
    except ConfigError as e:
        raise ValueError(f"--model overrides {' '.join(words)!r}: {e}") from None
    except SystemExit:  # tyro has printed what is wrong (an unknown field, a bad value) and exits
        raise ValueError(f"--model overrides {' '.join(words)!r} are not valid (the message above)") from None


def needs_teacher(cfg) -> bool:
    return cfg.separate_wrist and (cfg.wrist.target == "latent" or cfg.wrist.encoder == "teacher")


@contextmanager
def _lock(path: Path, wait_for_it: bool):
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("a") as f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | (0 if wait_for_it else fcntl.LOCK_NB))
        except BlockingIOError:
            raise RuntimeError(f"{path.parent} is being run by another process (lock {path.name})") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class Study:
    def __init__(self, cfg: StudyConfig):
        self.cfg = cfg
        self.spec = get_study(cfg.study)
        self.suite, tasks = resolve_run(cfg.suite, cfg.setting, list(cfg.tasks), cfg.episodes)
        self.tasks = [t.name for t in tasks]
        self.preset = preset_for_suite(self.suite)
        self.base = _with_overrides(self.preset, cfg.model_overrides)
        self.arms: list[Arm] = [self.spec.arm(a) for a in cfg.arms] if cfg.arms else list(self.spec.arms)
        if not cfg.seeds:
            raise ValueError("give at least one training seed")
        if cfg.parallel < 1:
            raise ValueError(f"--parallel must be >= 1 (got {cfg.parallel})")
        self.root = Path(cfg.out)
        self.data = Path(cfg.data) if cfg.data else self.root / "data"
        if cfg.data:
            self._check_data()
        self.teacher = Path(cfg.teacher) if cfg.teacher else self.root / "teacher"
        self.need_teacher = any(needs_teacher(a.config(self.base)) for a in self.arms)
        self.cut: list[str] = []
        self.estimate_h: float | None = None
        if cfg.budget_hours is not None:
            self._fit_budget()

    def _check_data(self) -> None:
        """A reused `sim demos` dataset must be of this study's suite, setting and tasks: trained on
        one setting and evaluated on another, every arm would be scored out of distribution
        without anyone having asked for it."""
        report = self.data / "demo_report.json"
        if not report.is_file():
            return  # not written by `sim demos` (e.g. converted data): nothing recorded to check
        rec = read_json_object(report)
        c = self.cfg
        for key, want in (("suite", c.suite), ("setting", c.setting)):
            if key in rec and rec[key] != want:
                raise ValueError(f"--data {self.data} holds {key} '{rec[key]}' demos; this study runs {key} "
                                 f"'{want}' (pass --{key} {rec[key]}, or let the study record its own demos)")
        missing = [t for t in self.tasks if "tasks" in rec and t not in rec["tasks"]]
        if missing:
            raise ValueError(f"--data {self.data} has no demos of {missing}")

    # ------------------------------------------------------------------ plan
    def arm_config(self, arm: Arm):
        from futureduet.configs.overrides import with_teacher

        cfg = arm.config(self.base)
        return with_teacher(cfg, str(self.teacher.resolve())) if needs_teacher(cfg) else cfg

    def cache_dir(self, arm: Arm) -> Path:
        from futureduet.targets.build import config_fingerprint

        return self.root / "caches" / config_fingerprint(self.arm_config(arm))[:12]

    def run_dir(self, arm: Arm, seed: int) -> Path:
        return self.root / "arms" / arm.name / f"seed_{seed}"

    def jobs(self) -> list[tuple[Arm, int]]:
        return [(a, s) for s in self.cfg.seeds for a in self.arms]

    def work(self) -> budget.Work:
        from futureduet.training.checkpointing import training_finished

        trained, evaluated = set(), {}
        for a, s in self.jobs():
            d = self.run_dir(a, s)
            if training_finished(d / "run", self.cfg.train_steps):
                trained.add((a.name, s))
            res = d / "eval" / "results.json"
            if res.is_file():
                evaluated[(a.name, s)] = json.loads(res.read_text()).get("episodes_per_task", 0)
        return budget.Work(
            arms=tuple(a.name for a in self.arms), seeds=tuple(self.cfg.seeds), eval_episodes=self.cfg.eval_episodes,
            tasks=len(self.tasks), demo_episodes=self.cfg.episodes, train_steps=self.cfg.train_steps,
            batch_size=self.cfg.batch_size, teacher_steps=self.cfg.teacher_steps,
            need_demos=self.cfg.data is None and not (self.data / "meta" / "info.json").is_file(),
            need_teacher=self.need_teacher and not (self.teacher / "model.safetensors").is_file(),
            cache_groups={a.name: self.cache_dir(a).name for a in self.arms}, trained=frozenset(trained),
            evaluated=evaluated, parallel=self.cfg.parallel, drop_order=self.spec.drop_order)

    def costs(self) -> budget.Costs:
        return budget.measured_costs(self.root)

    def _fit_budget(self) -> None:
        w, cut, est = budget.fit(self.work(), self.costs(), self.cfg.budget_hours)
        self.cfg = dataclasses.replace(self.cfg, seeds=w.seeds, eval_episodes=w.eval_episodes)
        self.arms = [a for a in self.arms if a.name in w.arms]
        self.need_teacher = any(needs_teacher(a.config(self.base)) for a in self.arms)
        self.cut, self.estimate_h = cut, est

    def plan(self) -> dict:
        c = self.cfg
        plan = {
            "study": self.spec.name, "description": self.spec.description, "suite": self.suite.name,
            "setting": c.setting, "tasks": self.tasks, "preset": self.preset, "data": str(self.data.resolve()),
            "arms": self._arm_entries(self.arms),
            "seeds": list(c.seeds), "train_steps": c.train_steps, "batch_size": c.batch_size,
            "eval_episodes_per_task": c.eval_episodes, "compile_eval": c.compile_eval,
            "eval_batch": c.eval_batch,
            "eval_seeds": [EVAL_SEED_BASE, EVAL_SEED_BASE + c.eval_episodes - 1],
            "trainings": len(self.arms) * len(c.seeds), "teacher": self.need_teacher, "parallel": c.parallel,
            "estimate_hours": round(budget.estimate_hours(self.work(), self.costs()), 2),
            "cost_model": budget.describe(self.costs()),
        }
        if c.model_overrides:  # absent otherwise, so plans from before the option still merge with new ones
            plan["model_overrides"] = list(c.model_overrides)
        if c.budget_hours is not None:
            plan["budget"] = {"hours": c.budget_hours, "estimate_hours": round(self.estimate_h, 2),
                              "cut": self.cut or ["nothing"]}
        return plan

    def _data_identity(self) -> dict:
        """The demos' content fingerprint, so `study report --merge` compares what was trained on,
        not where it lay: demos regenerated elsewhere merge, other demos at the same path do not.
        Once per study process (the demos exist only after the shared stage)."""
        if not hasattr(self, "_data_fp"):
            from futureduet.data.lerobot_dataset import LeRobotDataset

            self._data_fp = LeRobotDataset(self.data).fingerprint() if (self.data / "meta" / "info.json").is_file() else None
        return {"data_fingerprint": self._data_fp} if self._data_fp else {}

    def _arm_entries(self, arms: list[Arm]) -> list[dict]:
        return [{**asdict(a), "cache": self.cache_dir(a).name} for a in arms]

    def conditions(self, arm: Arm) -> dict:
        """What a run's result depends on besides its training seed: kept in its result.json, so a
        later `study run` in the same directory can tell which earlier runs it may count."""
        c = self.cfg
        return {"study": self.spec.name, "suite": self.suite.name, "setting": c.setting, "tasks": self.tasks,
                "data": str(self.data.resolve()), "train_steps": c.train_steps, "batch_size": c.batch_size,
                "eval_episodes_per_task": c.eval_episodes, "config": self.arm_config(arm).to_dict()}

    def earlier_runs(self, skip) -> dict[tuple[str, int], dict]:
        """Finished runs of this study's arms left in OUT by earlier invocations (other `--arms` or
        `--seeds`) under the same conditions, so one directory filled by several commands, even two
        at once, has one table. A run from before result.json recorded its conditions is not
        counted (nothing to check it against); `study report --merge` can still add it."""
        found = {}
        for arm in self.spec.arms:
            want = None
            for res in sorted((self.root / "arms" / arm.name).glob("seed_*/result.json")):
                try:
                    row = json.loads(res.read_text())
                except (OSError, ValueError):
                    continue  # being written this instant, or damaged: its own re-run rewrites it
                if not isinstance(row, dict) or "conditions" not in row or (arm.name, row.get("seed")) in skip:
                    continue
                want = want or json.loads(json.dumps(self.conditions(arm)))  # as it reads back from JSON
                if row.pop("conditions") == want:
                    found[(arm.name, row["seed"])] = row
        return found

    # ------------------------------------------------------------------ stages
    def _bars(self) -> bool:
        return self.cfg.progress and sys.stderr.isatty() and self.cfg.parallel == 1

    def shared(self) -> None:
        from futureduet import pipeline as pl
        from futureduet.sim.demos import DemoConfig

        c = self.cfg
        if c.data is None:
            pl.demos(DemoConfig(suite=c.suite, setting=c.setting, episodes=c.episodes, tasks=tuple(self.tasks),
                                out=str(self.data), workers=c.workers, progress=self._bars()))
        elif not (self.data / "meta" / "norm_stats.json").is_file():  # a dataset from before writers made them
            pl.stats(pl.StatsConfig(data=str(self.data), model=self.base))
        if self.need_teacher:
            if c.teacher is not None:
                if not (self.teacher / "model.safetensors").is_file():
                    raise FileNotFoundError(f"--teacher {c.teacher}: no model.safetensors there")
            else:
                pl.teacher(pl.TeacherConfig(model=self.base, data=(str(self.data),),
                                            out=str(self.teacher), steps=c.teacher_steps, progress=self._bars()))

    def run_arm(self, arm: Arm, seed: int) -> dict:
        """One job: cache -> train -> eval -> deployed cost; its row of study.json."""
        from futureduet import pipeline as pl
        from futureduet.eval.sim_eval import EvalConfig
        from futureduet.training.checkpointing import latest_checkpoint, list_checkpoints
        from futureduet.training.config import TrainConfig

        c = self.cfg
        d = self.run_dir(arm, seed)
        d.mkdir(parents=True, exist_ok=True)
        with _lock(d / ".lock", wait_for_it=False):
            cfg = self.arm_config(arm)
            (d / "config.json").write_text(json.dumps(cfg.to_dict(), indent=2))
            cache, run, timings = self.cache_dir(arm), d / "run", {}

            def status(stage: str) -> None:  # read by the study process for its progress line
                (d / "status.json").write_text(json.dumps({"stage": stage, "pid": os.getpid()}))

            t0 = time.perf_counter()
            status("cache")
            with _lock(cache.with_name(cache.name + ".lock"), wait_for_it=True):  # arms sharing it wait
                before = pl.run_id(cache, "cache")
                pl.cache(pl.CacheConfig(model=cfg, data=str(self.data), out=str(cache)))
                if pl.run_id(cache, "cache") != before:
                    timings["cache_s_per_demo"] = (time.perf_counter() - t0) / max(c.episodes * len(self.tasks), 1)
            status("train")
            t1, last = time.perf_counter(), latest_checkpoint(run / "checkpoints")
            start = list_checkpoints(run / "checkpoints")[-1][0] if last is not None else 0
            before = pl.run_id(run, "train")
            trained = pl.train(TrainConfig(
                model=cfg, out=str(run), data=str(self.data), cache=str(cache), **dict(recipe_for(cfg), steps=c.train_steps),
                batch_size=c.batch_size, seed=seed, save_every=max(c.train_steps // 4, 1), keep_last=1,
                threads=c.threads, num_workers=1, progress=False))
            train_run = pl.run_id(run, "train")
            if train_run != before and c.train_steps > start:
                timings["train_s_per_step"] = (time.perf_counter() - t1) / (c.train_steps - start) * 8 / c.batch_size
            t_train = time.perf_counter() - t0
            status("eval")
            t2 = time.perf_counter()
            before = pl.run_id(d / "eval", "eval")
            ev = pl.evaluate(EvalConfig(policy=str(trained["deployed"]), suite=c.suite, setting=c.setting,
                                        episodes=c.eval_episodes, tasks=tuple(self.tasks), out=str(d / "eval"),
                                        workers=c.workers, videos=1, progress=self._bars(),
                                        compile=c.compile_eval, batch=c.eval_batch))
            res = json.loads(ev["results"].read_text())
            new = res.get("throughput", {}).get("new_episodes", 0)
            if pl.run_id(d / "eval", "eval") != before and new:
                timings["eval_s_per_episode"] = (time.perf_counter() - t2) / new
            if timings:
                old = json.loads((d / "timings.json").read_text()) if (d / "timings.json").is_file() else {}
                (d / "timings.json").write_text(json.dumps({**old, **timings}))
            cost_path = d / "deployed_cost.json"  # measured once per trained model, not on every resume
            cost = json.loads(cost_path.read_text()) if cost_path.is_file() else {}
            if cost.get("train_run") != train_run:
                cost = {**deployed_cost(trained["deployed"]), "train_run": train_run}
                cost_path.write_text(json.dumps(cost))
            # train_and_cache_s: this command's wall time (about 0 when it only resumed an evaluation);
            # train_s / eval_s: the whole job's compute, from its metrics and episode records.
            row = {"arm": arm.name, "seed": seed, "mean_success": res["mean_success"],
                   "tasks": {t: v["success"] for t, v in res["tasks"].items()},
                   "episodes_per_task": res["episodes_per_task"], "train_and_cache_s": round(t_train, 1),
                   **budget.spent_seconds(run, d / "eval"),
                   "deployed_params": cost["deployed_params"], "infer_ms": cost["infer_ms"]}
            # atomic: another study process may be reading it (earlier_runs)
            write_json_atomic(d / "result.json", {**row, "conditions": self.conditions(arm)})
            status("done")
            return row

    # ------------------------------------------------------------------ the study
    def run(self) -> dict:
        plan = self.plan()
        if self.cut:
            print(f"study {self.spec.name}: --budget-hours {self.cfg.budget_hours:g}: cut "
                  f"{'; '.join(self.cut)}; planned {self.estimate_h:.2f} h", file=sys.stderr, flush=True)
        if self.cfg.dry_run:
            return {"plan": plan, "runs": []}
        self.root.mkdir(parents=True, exist_ok=True)
        self.shared()
        jobs = self.jobs()
        rows: dict[tuple[str, int], dict] = {}
        if self.cfg.parallel == 1 or len(jobs) == 1:
            for arm, seed in jobs:
                print(f"\n=== study {self.spec.name}: arm {arm.name}, seed {seed} ===", flush=True)
                rows[(arm.name, seed)] = self.run_arm(arm, seed)
                self.write(plan, rows)
        else:
            self._run_parallel(plan, jobs, rows)
        result = self.write(plan, rows)
        if self.cfg.readout_queries > 0:
            result["readout"] = self.readout()
        return result

    def _run_parallel(self, plan: dict, jobs: list[tuple[Arm, int]], rows: dict) -> None:
        from futureduet.studies.progress import Progress

        c = self.cfg
        prog = Progress(self.spec.name, len(jobs), c.parallel, c.train_steps, c.eval_episodes, len(self.tasks),
                        self.costs(), c.batch_size)
        failed: list[str] = []
        started = time.time()
        ctx = get_context("spawn")  # a fresh interpreter per job process: no forked torch/OpenMP state
        with ProcessPoolExecutor(c.parallel, mp_context=ctx, initializer=_job_init, initargs=(c.threads,)) as pool:
            futs = {pool.submit(_job, c, arm.name, seed): (arm, seed) for arm, seed in jobs}
            pending, last = set(futs), 0.0
            while pending:
                done, pending = wait(pending, timeout=5.0, return_when=FIRST_COMPLETED)
                for f in done:
                    arm, seed = futs[f]
                    try:
                        rows[(arm.name, seed)] = f.result()
                    except Exception as e:  # noqa: BLE001 - the other jobs carry on; a re-run resumes this one
                        failed.append(f"arm {arm.name} seed {seed}: {e}")
                        print(f"study {self.spec.name}: {failed[-1]}", file=sys.stderr, flush=True)
                        for p in pending:
                            p.cancel()  # start nothing new; the running jobs finish
                    self.write(plan, rows)
                if c.progress and pending and (done or time.time() - last >= c.progress_every):
                    running = {f"{a.name}/s{s}": self.run_dir(a, s) for f2, (a, s) in futs.items()
                               if f2 in pending and _started(self.run_dir(a, s), started)}
                    queued = sum(1 for f2 in pending if not f2.cancelled()) - len(running)
                    print(prog.line(running, len(rows), queued), file=sys.stderr, flush=True)
                    last = time.time()
                pending = {p for p in pending if not p.cancelled()}
        if failed:
            raise RuntimeError(f"{len(failed)} job(s) failed ({failed[0]}); re-run the same command to resume")

    def readout(self) -> str:
        """The paper's readout diagnostics over the arms (first training seed), matched queries."""
        from futureduet.diagnostics.run import DiagnoseConfig, run_diagnostics

        out = self.root / "readout"
        seed = self.cfg.seeds[0]
        run_diagnostics(DiagnoseConfig(
            checkpoints=tuple(str(self.run_dir(a, seed) / "run" / "deployed") for a in self.arms),
            labels=tuple(a.name for a in self.arms), data=str(self.data), out=str(out),
            queries=self.cfg.readout_queries, progress=self.cfg.progress and sys.stderr.isatty()))
        return str(out)

    def write(self, plan: dict, rows: dict) -> dict:
        from futureduet.studies.report import main_effects, paper_orderings, summarize_runs, write_report

        plan = {**plan, **self._data_identity()}
        earlier = self.earlier_runs(skip=rows)
        if earlier:
            names = {a.name for a in self.arms} | {k[0] for k in earlier}
            arms = [a for a in self.spec.arms if a.name in names]
            plan = {**plan, "arms": self._arm_entries(arms),
                    "seeds": sorted({*plan["seeds"], *(k[1] for k in earlier)}),
                    "earlier_runs": [f"{a}/seed_{s}" for a, s in sorted(earlier)]}
        else:
            arms = self.arms
        rows = {**earlier, **rows}
        order = {a.name: i for i, a in enumerate(arms)}
        runs = [rows[k] for k in sorted(rows, key=lambda k: (order[k[0]], k[1]))]
        result = {"plan": plan, "runs": runs,
                  "summary": summarize_runs(runs, [a.name for a in arms], self.tasks, self.cfg.eval_episodes),
                  "orderings": paper_orderings(plan, runs), "effects": main_effects(plan, runs)}
        write_json_atomic(self.root / "study.json", result, indent=2)
        write_report(result, self.root)
        return result


def _started(d: Path, since: float) -> bool:
    """The job in `d` is running in this session (its status is newer than the session, not done)."""
    st = d / "status.json"
    try:
        return st.stat().st_mtime >= since - 1 and json.loads(st.read_text()).get("stage") != "done"
    except (OSError, json.JSONDecodeError):
        return False  # not started, or being rewritten this instant


def _job_init(threads: int) -> None:
    """Job process: its own torch threads, and stop (SIGTERM: training checkpoints first) when the
    study process dies, so a re-run never finds an orphan still writing the same run directory."""
    try:
        import ctypes
        import signal

        ctypes.CDLL("libc.so.6", use_errno=True).prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass  # not Linux: the lock still keeps a second process off a running job
    import torch

    torch.set_num_threads(threads)


def _job(cfg: StudyConfig, arm: str, seed: int) -> dict:
    """One job in a job process; its output goes to the job's job.log, so the study's console holds
    only the progress lines (two trainings' logs interleaved line by line would be unreadable)."""
    s = Study(dataclasses.replace(cfg, budget_hours=None))  # the parent already applied the budget
    a = s.spec.arm(arm)
    d = s.run_dir(a, seed)
    d.mkdir(parents=True, exist_ok=True)
    sys.stdout.flush()
    sys.stderr.flush()
    with (d / "job.log").open("a") as log:
        os.dup2(log.fileno(), 1)  # the file descriptors, so native libraries' output lands there too
        os.dup2(log.fileno(), 2)
    try:
        return s.run_arm(a, seed)
    except Exception as e:  # noqa: BLE001 - re-raised, named, with where its traceback is
        import traceback

        traceback.print_exc()  # into job.log
        raise RuntimeError(f"{type(e).__name__}: {e} (log: {d / 'job.log'})") from None
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        study = parent_process()  # the study process that started this job process
        if study is not None and os.getppid() != study.pid:
            # The study process died mid-job: training caught the SIGTERM, checkpointed and
            # stopped. Nobody is left to take this result or send the next job, and an idle pool
            # worker would wait on its call queue forever, so the process ends here.
            os._exit(143)


def deployed_cost(deployed: Path, runs: int = 10) -> dict:
    """Deployed parameter count and median CPU latency of one `Policy.infer` (batch 1, one thread):
    a rough, same-machine comparison between arms; `futureduet bench latency` is the benchmark."""
    import torch

    from futureduet.policy import Policy
    from futureduet.policy.spec import fake_policy_observation

    policy = Policy.from_pretrained(deployed, device="cpu")
    obs = fake_policy_observation(policy.config)
    times = []
    with torch.inference_mode():
        for i in range(runs + 2):
            t = time.perf_counter()
            policy.infer(obs)
            if i >= 2:
                times.append(time.perf_counter() - t)
    params = sum(p.numel() for p in policy.model.parameters())
    return {"deployed_params": int(params), "infer_ms": round(1000 * statistics.median(times), 1)}


def run_study(cfg: StudyConfig) -> dict:
    get_suite(cfg.suite)  # unknown suite: the listed error before anything runs
    return Study(cfg).run()
