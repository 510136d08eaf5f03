"""`futureduet study run`: demos -> (teacher) -> per arm and seed: cache -> train -> eval -> table.

Layout of OUT (every stage resumes; re-running the same command continues where it stopped):

    OUT/data/                     expert demos (shared by all arms; or --data DIR)
    OUT/teacher/                  embedded V-JEPA-style teacher (only if an arm needs it)
    OUT/caches/<fingerprint>/     target caches, shared by arms whose cached targets agree
    OUT/arms/<arm>/seed_<s>/      config.json, run/ (training, deployed/), eval/ (results.json),
                                  deployed_cost.json
    OUT/study.json, study.md, study.png
    OUT/readout/                  with --readout-queries N: `diagnose readout` over the arms

Every arm is evaluated on the same evaluation seeds; training seeds vary the initialisation and
the data order. The stages are the project's own commands, run in this process.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

from futureduet.sim.suites import EVAL_SEED_BASE, get_suite, resolve_run
from futureduet.studies.specs import Arm, get_study, preset_for_suite


@dataclass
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
    train_steps: int = 600
    batch_size: int = 8
    seeds: tuple[int, ...] = (0,)
    eval_episodes: int = 10
    arms: tuple[str, ...] = ()  # subset of the study's arms (default: all)
    workers: int = 1
    threads: int = 1
    readout_queries: int = 0  # > 0: run `diagnose readout` on every arm's first-seed checkpoint
    progress: bool = True
    dry_run: bool = False


def needs_teacher(cfg) -> bool:
    return cfg.separate_wrist and (cfg.wrist.target == "latent" or cfg.wrist.encoder == "teacher")


def _check(code, stage: str) -> None:
    if code not in (0, None):
        raise RuntimeError(f"study stage '{stage}' failed with exit code {code}")


class Study:
    def __init__(self, cfg: StudyConfig):
        self.cfg = cfg
        self.spec = get_study(cfg.study)
        self.suite, tasks = resolve_run(cfg.suite, cfg.setting, list(cfg.tasks), cfg.episodes)
        self.tasks = [t.name for t in tasks]
        self.preset = preset_for_suite(self.suite)
        self.arms: list[Arm] = [self.spec.arm(a) for a in cfg.arms] if cfg.arms else list(self.spec.arms)
        if not cfg.seeds:
            raise ValueError("give at least one training seed")
        self.root = Path(cfg.out)
        self.data = Path(cfg.data) if cfg.data else self.root / "data"
        self.teacher = Path(cfg.teacher) if cfg.teacher else self.root / "teacher"
        self.need_teacher = any(needs_teacher(a.config(self.preset)) for a in self.arms)

    # ------------------------------------------------------------------ plan
    def arm_config(self, arm: Arm):
        from futureduet.targets.config_args import with_teacher

        cfg = arm.config(self.preset)
        return with_teacher(cfg, str(self.teacher.resolve())) if needs_teacher(cfg) else cfg

    def cache_dir(self, arm: Arm) -> Path:
        from futureduet.targets.build import config_fingerprint

        return self.root / "caches" / config_fingerprint(self.arm_config(arm))[:12]

    def run_dir(self, arm: Arm, seed: int) -> Path:
        return self.root / "arms" / arm.name / f"seed_{seed}"

    def plan(self) -> dict:
        return {
            "study": self.spec.name, "description": self.spec.description, "suite": self.suite.name,
            "setting": self.cfg.setting, "tasks": self.tasks, "preset": self.preset,
            "arms": [{**asdict(a), "cache": self.cache_dir(a).name} for a in self.arms],
            "seeds": list(self.cfg.seeds), "train_steps": self.cfg.train_steps,
            "eval_episodes_per_task": self.cfg.eval_episodes,
            "eval_seeds": [EVAL_SEED_BASE, EVAL_SEED_BASE + self.cfg.eval_episodes - 1],
            "trainings": len(self.arms) * len(self.cfg.seeds), "teacher": self.need_teacher,
        }

    # ------------------------------------------------------------------ stages
    def _progress(self) -> list[str]:
        return [] if self.cfg.progress and sys.stderr.isatty() else ["--no-progress"]

    def shared(self) -> None:
        from futureduet.data.cli import main as data_main
        from futureduet.sim.cli import main as sim_main
        from futureduet.targets.teacher_cli import main as teacher_main

        c = self.cfg
        if c.data is None:
            _check(sim_main(["demos", "--suite", c.suite, "--setting", c.setting, "--episodes", str(c.episodes),
                             "--tasks", ",".join(self.tasks), "--out", str(self.data), "--workers", str(c.workers),
                             *self._progress()]), "demos")
        if not (self.data / "meta" / "norm_stats.json").is_file():
            _check(data_main(["stats", str(self.data), "--config", self.preset]), "stats")
        if self.need_teacher and not (self.teacher / "model.safetensors").is_file():
            if c.teacher is not None:
                raise FileNotFoundError(f"--teacher {c.teacher}: no model.safetensors there")
            _check(teacher_main(["pretrain", "--config", self.preset, "--data", str(self.data), "--out",
                                 str(self.teacher), "--steps", str(c.teacher_steps)]), "teacher")

    def run_arm(self, arm: Arm, seed: int) -> dict:
        from futureduet.eval.cli import main as eval_main
        from futureduet.targets.cli import main as cache_main
        from futureduet.training.checkpointing import latest_checkpoint, training_finished
        from futureduet.training.cli import main as train_main

        c = self.cfg
        d = self.run_dir(arm, seed)
        d.mkdir(parents=True, exist_ok=True)
        cfg = self.arm_config(arm)
        cfg_path = d / "config.json"
        cfg_path.write_text(json.dumps(cfg.to_dict(), indent=2))
        cache, run, eval_dir = self.cache_dir(arm), d / "run", d / "eval"
        t0 = time.perf_counter()
        if not (cache / "cache.json").is_file():
            _check(cache_main(["--config", str(cfg_path), "--data", str(self.data), "--out", str(cache)]), "cache")
        trained = not training_finished(run, c.train_steps)
        if trained:
            args = ["--config", str(cfg_path), "--data", str(self.data), "--cache", str(cache), "--out", str(run),
                    "--steps", str(c.train_steps), "--batch-size", str(c.batch_size), "--seed", str(seed),
                    "--save-every", str(max(c.train_steps // 4, 1)), "--keep-last", "1",
                    "--threads", str(c.threads), "--num-workers", "1", "--no-progress"]
            if latest_checkpoint(run / "checkpoints") is not None:
                args.append("--resume")
            _check(train_main(args), "train")
        t_train = time.perf_counter() - t0
        if not (eval_dir / "results.json").is_file() or self._stale_eval(eval_dir):
            _check(eval_main(["sim", "--policy", str(run / "deployed"), "--suite", c.suite, "--setting", c.setting,
                              "--episodes", str(c.eval_episodes), "--tasks", ",".join(self.tasks), "--out",
                              str(eval_dir), "--workers", str(c.workers), "--videos", "1", *self._progress()]), "eval")
        res = json.loads((eval_dir / "results.json").read_text())
        cost_path = d / "deployed_cost.json"  # measured once per trained model, not on every resume
        if trained or not cost_path.is_file():
            cost_path.write_text(json.dumps(deployed_cost(run / "deployed")))
        return {"arm": arm.name, "seed": seed, "mean_success": res["mean_success"],
                "tasks": {t: v["success"] for t, v in res["tasks"].items()},
                "train_and_cache_s": round(t_train, 1), **json.loads(cost_path.read_text())}

    def _stale_eval(self, eval_dir: Path) -> bool:
        res = json.loads((eval_dir / "results.json").read_text())
        return res.get("episodes_per_task") != self.cfg.eval_episodes or sorted(res["tasks"]) != sorted(self.tasks)

    def run(self) -> dict:
        plan = self.plan()
        self.root.mkdir(parents=True, exist_ok=True)
        if self.cfg.dry_run:
            return {"plan": plan, "runs": []}
        self.shared()
        runs = []
        for arm in self.arms:
            for seed in self.cfg.seeds:
                print(f"\n=== study {self.spec.name}: arm {arm.name}, seed {seed} ===", flush=True)
                runs.append(self.run_arm(arm, seed))
                self.write(plan, runs)
        result = self.write(plan, runs)
        if self.cfg.readout_queries > 0:
            result["readout"] = self.readout()
        return result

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

    def write(self, plan: dict, runs: list[dict]) -> dict:
        from futureduet.studies.report import summarize_runs, write_report

        result = {"plan": plan, "runs": runs, "summary": summarize_runs(runs, [a.name for a in self.arms], self.tasks)}
        (self.root / "study.json").write_text(json.dumps(result, indent=2))
        write_report(result, self.root)
        return result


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
