"""Matched queries: the same (episode, frame) observations, noise and background draws for every
checkpoint, taken from a `futureduet sim demos` dataset with its oracle masks and skeletons."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from futureduet.data.lerobot_dataset import LeRobotDataset
from futureduet.policy.spec import MAIN_IMAGE_KEY, PROMPT_KEY, STATE_KEY, camera_key_map
from futureduet.sim.oracle import episode_skeleton_maps, load_episode, read_index
from futureduet.sim.suites import dataset_key


@dataclass(frozen=True)
class Query:
    episode: int
    frame: int
    task: str
    seed: int  # noise and background draws of this query (the same for every checkpoint)


def _object_frames(data_dir, episode: int, min_object_pixels: int, min_frame: int) -> np.ndarray:
    """Frames (>= min_frame) of an episode whose object mask has at least min_object_pixels."""
    masks = load_episode(data_dir, episode)["masks"]  # (T, 2, H, W)
    ok = np.nonzero(masks[:, 0].reshape(len(masks), -1).sum(1) >= min_object_pixels)[0]
    return ok[ok >= min_frame]


def select_queries(data_dir, n: int, *, seed: int = 0, min_object_pixels: int = 4,
                   min_frame: int = 1) -> list[Query]:
    """`n` queries spread evenly over the dataset's tasks (round robin, episodes shuffled with
    `seed`), each at a random frame where the object mask has at least `min_object_pixels`
    pixels. Frames before `min_frame` are skipped (the robot has not moved yet)."""
    if n < 1:
        raise ValueError(f"need at least one query, got {n}")
    ds = LeRobotDataset(data_dir)
    index = read_index(data_dir)["episodes"]
    rng = np.random.default_rng(seed)
    by_task: dict[str, list[int]] = {}
    for ep in sorted(int(e) for e in index):
        by_task.setdefault(ds.task(ep), []).append(ep)
    for eps in by_task.values():
        rng.shuffle(eps)
    frames: dict[int, np.ndarray] = {}  # eligible frames per episode, each episode read once

    def eligible(ep: int) -> np.ndarray:
        if ep not in frames:
            frames[ep] = _object_frames(data_dir, ep, min_object_pixels, min_frame)
        return frames[ep]

    queries: list[Query] = []
    cursor = {t: 0 for t in by_task}
    while len(queries) < n and any(cursor[t] < len(e) for t, e in by_task.items()):
        for task, eps in sorted(by_task.items()):
            if len(queries) >= n or cursor[task] >= len(eps):
                continue
            ep = eps[cursor[task]]
            cursor[task] += 1
            if eligible(ep).size:
                queries.append(Query(ep, int(rng.choice(eligible(ep))), task, int(rng.integers(2**31))))
    if len(queries) < n:
        # Fewer episodes than queries: reuse episodes at other frames rather than fail.
        base = list(queries)
        while base and len(queries) < n:
            q = base[len(queries) % len(base)]
            queries.append(Query(q.episode, int(rng.choice(eligible(q.episode))), q.task, int(rng.integers(2**31))))
    if not queries:
        raise ValueError(f"{data_dir}: no frame shows the task object ({min_object_pixels}+ mask pixels)")
    return queries


class QuerySource:
    """Feeds a policy the observations of a query and gives its oracle object mask / robot map."""

    def __init__(self, data_dir):
        self.data_dir = data_dir
        self.ds = LeRobotDataset(data_dir)
        self._oracle: dict[Query, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}

    def oracle(self, q: Query) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(main image (H, W, 3) uint8, object mask (H, W), robot skeleton map (H, W)) at q.frame.
        Kept per query: every checkpoint and the heatmaps read the same frames."""
        if q not in self._oracle:
            rec = load_episode(self.data_dir, q.episode)
            one = {**rec, "link_positions": rec["link_positions"][q.frame : q.frame + 1]}  # rasterise this frame only
            image = self.ds.frames(q.episode, dataset_key(MAIN_IMAGE_KEY), [q.frame])[0]
            self._oracle[q] = (image, rec["masks"][q.frame, 0], episode_skeleton_maps(one)[0, 0])
        return self._oracle[q]

    def model_inputs(self, policy, q: Query) -> dict:
        """Reset the policy, show it the frames its wrist history needs, return the model inputs
        at q.frame: the same observations, preprocessing and history rule as deployment."""
        cfg = policy.config
        keys = camera_key_map(cfg)
        missing = [k for k in keys if k not in self.ds.info.get("features", {})]
        if missing:
            raise ValueError(f"{self.data_dir} has no camera {missing[0]!r}, which checkpoint "
                             f"'{cfg.name}' reads; dataset cameras: {sorted(self.ds.info.get('features', {}))}")
        stride = int(getattr(cfg.wrist, "history_stride", 1))
        start = max(0, q.frame - (cfg.wrist.history - 1) * stride)
        frames = list(range(start, q.frame + 1))
        images = {pk: self.ds.frames(q.episode, dk, frames) for dk, pk in keys.items()}
        state = self.ds.vector(q.episode, "observation.state")
        policy.reset()
        out = None
        for i, t in enumerate(frames):
            obs = {pk: images[pk][i] for pk in images}
            obs[STATE_KEY] = state[t]
            obs[PROMPT_KEY] = q.task
            if t < q.frame:
                policy.observe(obs)
            else:
                out = policy.prepare(obs)
        assert out is not None
        return out
