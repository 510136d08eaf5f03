"""Building and verifying the offline target cache (`futureduet cache`).

Per window start (one per frame, see data/windows.py) the cache holds the codec latents of the
video window and the frozen teacher's latents of the future wrist clip of each wrist view; per
frame it holds the interaction masks and skeleton maps; per task string the text embeddings.
Everything is derived from the config, and the config fields that change any target are hashed
into the config fingerprint (`target_config_fields`), so a cache built for another resolution,
horizon, codec, teacher or camera mapping is refused as stale.

Work split: shards of `episodes_per_shard` episodes; rank i of N (accelerate `PartialState`, so
`accelerate launch` on N machines/GPUs just works) takes shards i::N, and within a rank `workers`
local processes split that list again. A rerun skips every finished, current shard.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import signal
from dataclasses import asdict
from pathlib import Path
from queue import Empty

import torch

from futureduet.data.errors import BadEpisode, DataError
from futureduet.data.lerobot_dataset import LeRobotDataset
from futureduet.data.transforms import to_model_images
from futureduet.data.windows import WindowSpec
from futureduet.targets import masks as M
from futureduet.targets.shards import (
    FORMAT,
    VERSION,
    ShardPlan,
    atomic_save_tensors,
    atomic_write_json,
    check_shard,
    plan_shards,
    read_cache_meta,
    read_json,
    read_manifest,
    sha256_file,
    write_shard,
)


# ----------------------------------------------------------------------------- what and for which config
def needed_targets(cfg) -> list[str]:
    out = ["video_latents", "text"]
    if cfg.separate_wrist and cfg.wrist.target == "latent" and cfg.wrist.encoder == "online":
        out.append("wrist_latents")
    if "mask" in cfg.main_targets:
        out.append("masks")
    if "skeleton" in cfg.main_targets:
        out.append("skeletons")
    return out


def target_config_fields(cfg) -> dict:
    """Exactly the config fields that change a cached target (and nothing that does not, so e.g.
    model widths or loss weights can change without rebuilding)."""
    t = needed_targets(cfg)
    f: dict = {
        "targets": t,
        "horizon": cfg.horizon,
        "video_stride": cfg.video_stride,
        "main_image_size": list(cfg.main_image_size),
        "main_camera_key": cfg.main_camera_key,
        "codec": _resolved_paths(asdict(cfg.codec), "pretrained_path"),
        "pathway": cfg.wrist.pathway,
        "text": {"kind": cfg.text_encoder, "path": _resolved(cfg.text_encoder_path), "len": cfg.text_len,
                 "dim": cfg.video.text_dim},
    }
    if cfg.wrist.pathway == "unified" or "wrist_latents" in t:
        f.update(wrist_camera_keys=list(cfg.wrist_camera_keys[: cfg.wrist.num_views]), wrist_image_size=list(cfg.wrist.image_size))
    if "wrist_latents" in t:
        f["teacher"] = _resolved_paths(asdict(cfg.wrist.teacher), "pretrained_path", "weights_path")
    if "masks" in t or "skeletons" in t:
        f.update(map_size=list(cfg.aux.map_size), mask_channels=cfg.aux.mask_channels, skeleton_channels=cfg.aux.skeleton_channels)
    # In the form cache.json stores them (tuples become lists), so verify compares like with like:
    # a tuple never equals the list read back, and every field holding one looked changed.
    return json.loads(json.dumps(f))


def _resolved(path: str | None) -> str | None:
    """A weights path as an absolute one: `--teacher T` in the run directory and `--teacher
    /abs/T` elsewhere name the same teacher, so they must not make the cache look stale."""
    return str(Path(path).expanduser().resolve()) if path else path


def _resolved_paths(fields: dict, *keys: str) -> dict:
    return {k: _resolved(v) if k in keys else v for k, v in fields.items()}


def fingerprint_of(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True).encode()).hexdigest()


def config_fingerprint(cfg) -> str:
    return fingerprint_of(target_config_fields(cfg))


def _dir_id(path) -> str:
    """Content id of a local model directory (configs + the first MiB of each weight file)."""
    p = Path(path)
    h = hashlib.sha256()
    for f in sorted(p.rglob("*")):
        if f.is_file() and (f.suffix == ".json" or f.suffix in (".safetensors", ".bin", ".pt")):
            h.update(f.relative_to(p).as_posix().encode())
            with open(f, "rb") as fh:
                h.update(fh.read(1 << 20))
            h.update(str(f.stat().st_size).encode())
    return h.hexdigest()[:16]


# ----------------------------------------------------------------------------- producers
class TargetBuilder:
    """Computes every needed target of one episode; models are built once per process."""

    def __init__(self, cfg, dataset: LeRobotDataset, *, sam3_path=None, vocabulary=None, robot=None,
                 batch_size: int = 16, device: str = "cpu", skeleton_sigma: float = 1.0):
        self.cfg, self.ds, self.bs, self.device = cfg, dataset, batch_size, device
        self.targets = needed_targets(cfg)
        self.spec = WindowSpec.from_config(cfg)
        self.wrist_keys = list(cfg.wrist_camera_keys[: cfg.wrist.num_views]) if cfg.uses_wrist_views else []
        keys = [cfg.main_camera_key] + (self.wrist_keys if (cfg.wrist.pathway == "unified" or "wrist_latents" in self.targets) else [])
        dataset.require(keys)
        self.sigma = skeleton_sigma
        self.oracle = M.has_oracle(dataset.root)
        self.sam3 = None
        if "masks" in self.targets and not self.oracle:
            if not sam3_path or not vocabulary:
                raise DataError(
                    "the config predicts masks but the dataset has no oracle/ masks: pass --sam3 DIR (a local SAM 3 "
                    "checkpoint) and --vocabulary FILE (task -> object/target phrases)", file=dataset.root)
            self.sam3 = M.Sam3Masker(sam3_path, M.load_vocabulary(vocabulary), device=device)
        self.urdf = None
        if "skeletons" in self.targets and not self.oracle:
            if not robot:
                raise DataError(
                    "the config predicts skeletons but the dataset has no oracle/ link positions: pass --robot FILE "
                    "(URDF + joint mapping + camera calibration, see targets/kinematics.py) or drop 'skeleton' from "
                    "main_targets", file=dataset.root)
            from futureduet.targets.kinematics import RobotDescription, UrdfSkeleton

            self.urdf = UrdfSkeleton(RobotDescription.load(robot))
        from futureduet.models.codec import build_codec

        # Fixed seed: a randomly initialised codec/teacher (tests, smoke runs) must give the same
        # targets in every process, or a resumed cache would mix two different random networks.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(0)
            self.codec = build_codec(cfg.codec).to(device).eval()
            self.teacher = None
            if "wrist_latents" in self.targets:
                from futureduet.models.teacher import build_teacher

                self.teacher = build_teacher(cfg.wrist.teacher).to(device).eval()

    def producers(self) -> dict:
        c = self.cfg
        out = {"codec": "pixel" if c.codec.kind == "pixel" else
               f"wan_vae:{_dir_id(c.codec.pretrained_path) if c.codec.pretrained_path else 'random-init'}"}
        if self.teacher is not None:
            t = c.wrist.teacher
            out["teacher"] = f"{t.kind}:{_dir_id(t.pretrained_path) if t.pretrained_path else 'random-init'}"
            info = Path(t.pretrained_path or "/nonexistent") / "futureduet_teacher.json"
            if info.is_file():  # written by `futureduet teacher pretrain`: what the teacher was trained on
                out["teacher_info"] = json.loads(info.read_text())
        if "masks" in self.targets:
            out["masks"] = "oracle" if self.oracle else self.sam3.model_id
        if "skeletons" in self.targets:
            src = "oracle" if self.oracle else f"urdf-fk:{self.urdf.robot.urdf.name}"
            out["skeletons"] = f"{src}-projection:sigma={self.sigma}"
        return out

    def _images(self, ep: int, key: str, size) -> torch.Tensor:
        return to_model_images(self.ds.frames(ep, key), size)  # (L, 3, h, w)

    @torch.no_grad()
    def episode(self, ep: int) -> dict[str, torch.Tensor]:
        info = self.ds.episode(ep)
        L, spec, cfg = info.length, self.spec, self.cfg
        out = {"episode_index": torch.full((L,), ep, dtype=torch.int64), "frame_index": torch.arange(L)}
        main = self._images(ep, cfg.main_camera_key, cfg.main_image_size)
        if main.shape[0] != L:
            raise DataError(f"camera {cfg.main_camera_key!r} gave {main.shape[0]} frames for {L} table rows", episode=ep)
        wrists = {k: self._images(ep, k, cfg.wrist.image_size) for k in self.wrist_keys
                  if cfg.wrist.pathway == "unified" or self.teacher is not None}
        video = main
        if cfg.wrist.pathway == "unified" and wrists:
            from futureduet.models.tiling import tile_views

            video = tile_views(main, torch.stack([wrists[k] for k in self.wrist_keys], 1))
        lat = []
        for s in range(0, L, self.bs):
            starts = range(s, min(L, s + self.bs))
            clip = torch.stack([video[spec.video(t, L)[0]] for t in starts])  # (B, Tv, 3, H, W)
            lat.append(self.codec.encode(clip.transpose(1, 2).to(self.device)).to(torch.float16).cpu())
        out["video_latents"] = torch.cat(lat)
        if self.teacher is not None:
            views = []
            for k in self.wrist_keys:
                w, z = wrists[k], []
                for s in range(0, L, self.bs):
                    clip = torch.stack([w[spec.teacher_clip(t, L)[0]] for t in range(s, min(L, s + self.bs))])
                    z.append(self.teacher.encode_clip(clip.to(self.device)).to(torch.float16).cpu())
                views.append(torch.cat(z))
            out["wrist_latents"] = torch.stack(views, 1)  # (L, V, N, D)
        if "masks" in self.targets or "skeletons" in self.targets:
            orc = M.OracleEpisode.load(self.ds.root, ep) if self.oracle else None
            if self.oracle and orc is None:
                raise DataError("the dataset has oracle/ data but none for this episode", episode=ep, file=self.ds.root / "oracle")
            if "masks" in self.targets:
                if orc is not None:
                    m, v = M.oracle_masks(orc, L, cfg.aux.mask_channels, cfg.aux.map_size, ep)
                else:
                    m, v = self.sam3(self.ds.frames(ep, cfg.main_camera_key), self.ds.task(ep), cfg.aux.mask_channels, cfg.aux.map_size)
                out["masks"], out["mask_valid"] = m, v
            if "skeletons" in self.targets and orc is not None:
                h, w = self.ds.features[cfg.main_camera_key]["shape"][:2]
                out["skeletons"], out["skeleton_valid"] = M.oracle_skeletons(orc, L, (h, w), cfg.aux.map_size, ep, self.sigma)
            elif "skeletons" in self.targets:
                out["skeletons"], out["skeleton_valid"] = self.urdf.maps(self.ds.vector(ep, cfg.state_key), cfg.aux.map_size,
                                                                         self.sigma)
        return out

    def shard(self, plan: ShardPlan, skip_bad: bool) -> tuple[dict, list[BadEpisode]]:
        parts, bad = [], []
        for ep in plan.episodes:
            try:
                parts.append(self.episode(ep))
            except DataError as e:
                if not skip_bad:
                    raise
                bad.append(BadEpisode(ep, e.file, e.reason))
        if not parts:
            return {}, bad
        return {k: torch.cat([p[k] for p in parts]) for k in parts[0]}, bad


def source_fingerprint(ds: LeRobotDataset, plan: ShardPlan) -> str:
    return fingerprint_of([ds.episode_fingerprint(e) for e in plan.episodes])


# ----------------------------------------------------------------------------- text
def build_text(cfg, ds: LeRobotDataset, out: Path) -> dict:
    from futureduet.targets.text import TextEncoder

    enc = TextEncoder.from_config(cfg)
    tasks = sorted({ds.task(e.index) for e in ds.episodes})
    emb, mask = enc.encode(tasks)
    tpath = out / "text.safetensors"
    atomic_save_tensors(tpath, {"embeds": emb.to(torch.float16), "mask": mask})
    man = {"format": FORMAT, "version": VERSION, "tasks": tasks, "producer": enc.model_id, "config_fingerprint": config_fingerprint(cfg),
               "bytes": tpath.stat().st_size, "sha256": sha256_file(tpath)}
    atomic_write_json(out / "text.json", man)
    return man


# ----------------------------------------------------------------------------- build / verify
def _text_fingerprint(out: Path) -> str | None:
    """The config fingerprint text.json was built for; None when it is missing or damaged (rebuilt)."""
    try:
        return read_json(out / "text.json", "text.json").get("config_fingerprint")
    except DataError:
        return None


def _build_shards(args) -> list[str]:
    # on_shard(name) after each shard, built or already current: the progress bar's update in this
    # process, a manager queue's put from a worker process, or None.
    cfg, data, out, plans, kw, skip_bad, cfp, threads, on_shard = args
    if threads:
        torch.set_num_threads(threads)
    ds = LeRobotDataset(data)
    builder = TargetBuilder(cfg, ds, **kw)
    prods = builder.producers()
    done = []
    for plan in plans:
        sfp = source_fingerprint(ds, plan)
        if check_shard(out, plan, config_fingerprint=cfp, source_fingerprint=sfp) is not None:  # missing or stale
            tensors, bad = builder.shard(plan, skip_bad)
            write_shard(out, plan, tensors, {"config_fingerprint": cfp, "config_fields": target_config_fields(cfg),
                                                 "source_fingerprint": sfp, "producers": prods,
                                                 "skipped": [vars(b) for b in bad]})
            done.append(plan.name)
            # Test hooks: an exception, or a SIGKILL of this very process, right after a shard is written.
            if os.environ.get("FUTUREDUET_CACHE_FAIL_AFTER") == plan.name:
                raise RuntimeError(f"injected failure after {plan.name}")
            if os.environ.get("FUTUREDUET_CACHE_KILL_AFTER") == plan.name:
                os.kill(os.getpid(), signal.SIGKILL)
        if on_shard:
            on_shard(plan.name)
    return done


def build_cache(cfg, data, out, *, episodes_per_shard: int = 4, workers: int = 1, batch_size: int = 16,
                sam3_path=None, vocabulary=None, robot=None, skip_bad: bool = False, device: str = "cpu",
                rank: int | None = None, world: int | None = None, progress: bool = False) -> dict:
    """Build (or finish) the cache; returns a summary. Ranks default to accelerate's PartialState.
    `progress` draws a tqdm bar over this rank's shards (already-current shards count as done)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    from tqdm import tqdm

    out, data = Path(out), Path(data)
    if rank is None or world is None:
        from accelerate import PartialState

        st = PartialState(cpu=device == "cpu")
        rank, world = st.process_index, st.num_processes
    ds = LeRobotDataset(data)
    plans = plan_shards([e.index for e in ds.episodes], episodes_per_shard)
    cfp = config_fingerprint(cfg)
    out.mkdir(parents=True, exist_ok=True)
    if rank == 0:
        atomic_write_json(out / "cache.json", {
            "format": FORMAT, "version": VERSION, "config_name": cfg.name, "config_fingerprint": cfp,
            "config_fields": target_config_fields(cfg), "dataset": str(data.resolve()), "num_episodes": len(ds),
            "episodes_per_shard": episodes_per_shard, "shards": [{"index": p.index, "episodes": list(p.episodes)} for p in plans]})
        if _text_fingerprint(out) != cfp:
            build_text(cfg, ds, out)
    mine = plans[rank::world]
    kw = {"sam3_path": sam3_path, "vocabulary": vocabulary, "robot": robot, "batch_size": batch_size, "device": device}
    threads = max(1, (os.cpu_count() or 1) // workers) if workers > 1 else 0
    bar = tqdm(total=len(mine), desc=f"cache {out.name}" + (f" rank {rank}" if world > 1 else ""), unit="shard",
               dynamic_ncols=True, disable=not progress)
    with bar:
        if workers <= 1:
            built = _build_shards((cfg, data, out, mine, kw, skip_bad, cfp, threads, lambda _: bar.update(1)))
        else:
            ctx = mp.get_context("spawn")
            with contextlib.ExitStack() as stack:
                # A manager queue (picklable into spawned workers) carries each finished shard to the bar.
                queue = stack.enter_context(ctx.Manager()).Queue() if progress else None
                pool = stack.enter_context(ProcessPoolExecutor(workers, mp_context=ctx))
                report = queue.put if queue is not None else None  # a proxy's method pickles into the worker
                futures = [pool.submit(_build_shards, (cfg, data, out, mine[i::workers], kw, skip_bad, cfp, threads, report))
                           for i in range(workers)]
                while queue is not None and not all(f.done() for f in futures):
                    with contextlib.suppress(Empty):
                        queue.get(timeout=0.5)
                        bar.update(1)
                while queue is not None and not queue.empty():  # shards finished in the last poll
                    queue.get()
                    bar.update(1)
                built = [n for f in futures for n in f.result()]
    skipped = []
    for p in mine:  # skipped episodes are listed, never silently dropped
        mpath = out / "shards" / f"{p.name}.json"
        if mpath.is_file():
            skipped += read_manifest(mpath).get("skipped", [])
    return {"rank": rank, "world": world, "shards_total": len(plans), "shards_mine": len(mine), "built": sorted(built),
                "frames": sum(ds.episode(e).length for p in mine for e in p.episodes), "skipped": skipped}


def verify_cache(cache, cfg=None, data=None, checksum: bool = True) -> list[str]:
    """Every problem found, each naming its file; [] means the cache is complete and current."""
    cache = Path(cache)
    top = cache / "cache.json"
    if not top.is_file():
        return [f"{top}: missing (not a FutureDuet cache, or the build never started)"]
    meta = read_cache_meta(cache)  # damaged: DataError, not a list of shard problems
    cfp = meta["config_fingerprint"]
    problems = []
    if cfg is not None and config_fingerprint(cfg) != cfp:
        now, then = target_config_fields(cfg), meta.get("config_fields", {})
        diff = sorted(k for k in set(now) | set(then) if now.get(k) != then.get(k))
        problems.append(f"{top.name}: stale: built for config '{meta.get('config_name')}', fields that differ now: {diff}")
    ds = LeRobotDataset(data) if data is not None else None
    same_episodes = ds is not None
    if ds is not None:
        eps = sorted(e.index for e in ds.episodes)
        planned = sorted(e for s in meta["shards"] for e in s["episodes"])
        if eps != planned:
            same_episodes = False
            problems.append(f"{top.name}: stale: the dataset now has {len(eps)} episodes, the cache planned {len(planned)}")
    for s in meta["shards"]:
        plan = ShardPlan(int(s["index"]), tuple(s["episodes"]))
        sfp = source_fingerprint(ds, plan) if same_episodes else None
        r = check_shard(cache, plan, config_fingerprint=cfp, source_fingerprint=sfp, checksum=checksum)
        if r:
            problems.append(r)
    tj = cache / "text.json"
    try:
        t = read_json(tj, "text.json")
    except DataError as e:
        problems.append(e.reason)  # "text.json is missing" / "... is not valid JSON (...)"
    else:
        tp = cache / "text.safetensors"
        if not tp.is_file() or tp.stat().st_size != t.get("bytes") or (checksum and sha256_file(tp) != t.get("sha256")):
            problems.append("text.safetensors: missing, truncated or checksum mismatch")
        if t.get("config_fingerprint") != cfp:
            problems.append("text.json: stale: built with another config fingerprint")
    return problems
