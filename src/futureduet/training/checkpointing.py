"""Atomic, resumable training checkpoints: `RUN/checkpoints/step_NNNNNNNN/`.

Each checkpoint directory is a complete FutureDuet checkpoint (`FutureDuet.from_pretrained` and
`Policy.from_pretrained` load it) plus the training state:

    config.json, model.safetensors, meta.json, norm_stats.json   the model (save_pretrained layout)
    train_config.json                                             the full TrainConfig
    trainer_state.json       step, epoch, batch position in the epoch, samples seen, scheduler state
    optimizer.pt             optimizer.state_dict(): tensors and numbers only, read with weights_only=True
    rng.safetensors          torch CPU (and CUDA) generator states of every rank
    ema.safetensors          EMA weights (when --ema-decay is set)

Atomicity: everything is written into a hidden sibling `.tmp-step_...` and renamed into place in
one `os.replace`; only names matching `step_<8 digits>` count as checkpoints, so a process killed
at any moment leaves either the previous set or the new complete one, never a half-written one.
Stale temporary directories are removed the next time a run starts, and so are the export's
(`RUN/.deployed.*`, left when a kill lands inside `save_pretrained`).

Integrity: meta.json's sha256 manifest (models/checkpoint.py) covers model.safetensors and
ema.safetensors, and `read_checkpoint` checks it before resuming.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import tempfile
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from futureduet.models.checkpoint import CheckpointError, record_sha256, verify_sha256

STEP_RE = re.compile(r"^step_(\d{8})$")
REQUIRED = ("config.json", "model.safetensors", "meta.json", "train_config.json", "trainer_state.json", "optimizer.pt")


class ResumeError(RuntimeError):
    """A run directory that cannot be resumed; the message says why and what to do."""


def step_dir(root: Path, step: int) -> Path:
    return root / f"step_{step:08d}"


def list_checkpoints(root: Path) -> list[tuple[int, Path]]:
    """Complete checkpoints under RUN/checkpoints, oldest first."""
    if not root.is_dir():
        return []
    out = [(int(m.group(1)), p) for p in root.iterdir() if p.is_dir() and (m := STEP_RE.match(p.name))]
    return sorted(out)


def latest_checkpoint(root: Path) -> Path | None:
    ckpts = list_checkpoints(root)
    return ckpts[-1][1] if ckpts else None


def training_finished(run: Path, steps: int) -> bool:
    """RUN trained to `steps` (its newest checkpoint is that step) and exported its deployed model."""
    last = latest_checkpoint(run / "checkpoints")
    return last == step_dir(run / "checkpoints", steps) and (run / "deployed").is_dir()


def clean_stale(root: Path) -> None:
    """Remove temporary directories left by a write that was killed: under RUN/checkpoints (`root`)
    and the deployed export's siblings in RUN (`.deployed.<random>` staging, `.deployed.old`)."""
    stale = []
    if root.is_dir():
        stale += [p for p in root.iterdir() if p.name.startswith((".tmp-", ".step_"))]
    if root.parent.is_dir():
        stale += [p for p in root.parent.iterdir() if p.name.startswith(".deployed.") and p.is_dir()]
    for p in stale:
        shutil.rmtree(p, ignore_errors=True)


def prune(root: Path, keep_last: int) -> None:
    for _, p in list_checkpoints(root)[:-keep_last]:
        shutil.rmtree(p, ignore_errors=True)


def _fsync_tree(d: Path) -> None:
    # Rename is atomic, but without fsync a power cut could leave a renamed directory of empty files.
    for f in d.rglob("*"):
        if f.is_file():
            fd = os.open(f, os.O_RDONLY)
            try:
                os.fsync(fd)
            finally:
                os.close(fd)


def _write_json(path: Path, obj) -> None:
    path.write_text(json.dumps(obj, indent=2))


def write_checkpoint(
    root: Path,
    step: int,
    *,
    model,
    state_dict: dict[str, torch.Tensor] | None,
    optimizer_state: dict,
    trainer_state: dict,
    train_config: dict,
    rng_states: dict[str, torch.Tensor],
    ema_state: dict[str, torch.Tensor] | None = None,
    keep_last: int = 3,
    extra_dirs: dict[str, Path] | None = None,
    _before_rename=None,
) -> Path:
    """Write step `step` atomically (main process only). `model` is the unwrapped FutureDuet; when
    `state_dict` is given (gathered from FSDP/DeepSpeed shards) it replaces the model's own.
    `_before_rename` is a test hook called just before the final rename."""
    root.mkdir(parents=True, exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=f".tmp-step_{step:08d}.", dir=root))
    model_dir = stage / "model"
    model.save_pretrained(model_dir)  # config.json, model.safetensors, meta.json, norm_stats.json
    for f in model_dir.iterdir():
        os.replace(f, stage / f.name)
    model_dir.rmdir()
    if state_dict is not None:
        save_file({k: v.detach().contiguous().cpu() for k, v in state_dict.items()},
                  str(stage / "model.safetensors"), metadata={"format": "pt"})
    torch.save(optimizer_state, stage / "optimizer.pt")
    _write_json(stage / "trainer_state.json", trainer_state)
    _write_json(stage / "train_config.json", train_config)
    save_file({k: v.contiguous() for k, v in rng_states.items()}, str(stage / "rng.safetensors"))
    if ema_state is not None:
        save_file({k: v.detach().contiguous().cpu() for k, v in ema_state.items()}, str(stage / "ema.safetensors"))
    for name, src in (extra_dirs or {}).items():
        os.replace(src, stage / name)
    record_sha256(stage, [n for n in ("model.safetensors", "ema.safetensors") if (stage / n).is_file()])
    _fsync_tree(stage)
    if _before_rename is not None:
        _before_rename(stage)
    final = step_dir(root, step)
    if final.exists():  # the same step saved twice (e.g. Ctrl-C right after a periodic save)
        old = root / f".tmp-old-{final.name}"
        os.replace(final, old)
        os.replace(stage, final)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(stage, final)
    prune(root, keep_last)
    return final


def read_checkpoint(path: Path) -> dict:
    """Everything needed to resume from `path`, with clear errors for incomplete directories."""
    missing = [n for n in REQUIRED if not (path / n).is_file()]
    if missing:
        raise ResumeError(f"{path} is not a complete training checkpoint (missing {', '.join(missing)})")
    try:
        verify_sha256(path, json.loads((path / "meta.json").read_text()))
    except (CheckpointError, json.JSONDecodeError) as e:
        raise ResumeError(f"{path}: {e}") from None
    try:
        out = {
            "model": load_file(str(path / "model.safetensors")),
            # weights_only: the optimizer state holds tensors, numbers and lists only, so no pickle
            # code object from the file is ever executed.
            "optimizer": torch.load(path / "optimizer.pt", map_location="cpu", weights_only=True),
            "trainer_state": json.loads((path / "trainer_state.json").read_text()),
            "train_config": json.loads((path / "train_config.json").read_text()),
            "rng": load_file(str(path / "rng.safetensors")) if (path / "rng.safetensors").is_file() else {},
            "ema": load_file(str(path / "ema.safetensors")) if (path / "ema.safetensors").is_file() else None,
        }
    except Exception as e:  # noqa: BLE001 - truncated or foreign files
        raise ResumeError(f"{path}: could not read the checkpoint ({type(e).__name__}: {e})") from None
    if int(out["trainer_state"].get("step", -1)) < 0:
        raise ResumeError(f"{path / 'trainer_state.json'}: no step recorded")
    return out


def find_resume_point(run: Path) -> Path:
    """The newest complete checkpoint of RUN, or a ResumeError saying what is there instead."""
    if not run.is_dir():
        raise ResumeError(f"--resume: run directory {run} does not exist (start the run without --resume)")
    ckpt = latest_checkpoint(run / "checkpoints")
    if ckpt is None:
        raise ResumeError(f"--resume: {run}/checkpoints holds no complete step_NNNNNNNN checkpoint "
                          "(the run stopped before its first save); start again without --resume")
    return ckpt


# ---------------------------------------------------------------------------------------- RNG
def capture_rng() -> dict[str, torch.Tensor]:
    out = {"torch_cpu": torch.get_rng_state()}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        out["torch_cuda"] = torch.cuda.get_rng_state()
    return out


def restore_rng(states: dict[str, torch.Tensor], rank: int) -> None:
    cpu = states.get(f"torch_cpu_rank{rank}")
    if cpu is not None:
        torch.set_rng_state(cpu)
    cuda = states.get(f"torch_cuda_rank{rank}")
    if cuda is not None and torch.cuda.is_available():
        torch.cuda.set_rng_state(cuda)
