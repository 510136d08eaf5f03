"""save_pretrained / from_pretrained: safetensors weights + JSON config, never pickle.

Layout of a checkpoint directory:
    config.json        FutureDuetConfig as a dict (pretrained paths are kept for the record only)
    model.safetensors  the state dict (a deployed model holds no auxiliary parameter)
    meta.json          {"format": "futureduet", "version": 1, "deployed": bool,
                        "backbone_configs": {...},  (the VAE / teacher architectures actually loaded)
                        "sha256": {"model.safetensors": hex}}  (every weight file of the directory)
    norm_stats.json    normalisation statistics (optional; see docs/interfaces.md)

Integrity: safetensors checks its header, not the tensor bytes, so a flipped byte in the middle of
the weights would load and serve. `from_pretrained` therefore hashes every file listed under
`sha256` and refuses a mismatch; `verify=False` (`futureduet serve --no-verify`) skips the hashing
for very large files (about 2 s per GB). A checkpoint written before the manifest existed has no
`sha256` entry and loads with a warning.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import shutil
import tempfile
from pathlib import Path

import torch
from safetensors.torch import load_file, save_file

from futureduet.json_files import read_json_object

FORMAT, VERSION = "futureduet", 1
log = logging.getLogger("futureduet.checkpoint")


class CheckpointError(ValueError):
    """A checkpoint directory that cannot be loaded; the message names the file and the problem."""


def _write_json(path: Path, data: dict) -> None:
    path.write_text(json.dumps(data, indent=2, sort_keys=True))


# ----------------------------------------------------------------------------- sha256 manifest
def file_sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 22):
            h.update(chunk)
    return h.hexdigest()


def record_sha256(directory: Path, names: list[str]) -> None:
    """Add the sha256 of `names` (files of `directory`) to its meta.json (replacing older entries)."""
    meta = read_json_object(directory / "meta.json", CheckpointError)
    sums = dict(meta.get("sha256") or {})
    sums.update({n: file_sha256(directory / n) for n in names})
    meta["sha256"] = sums
    _write_json(directory / "meta.json", meta)


def verify_sha256(directory: Path, meta: dict) -> None:
    """Check every file listed in meta["sha256"]; `CheckpointError` naming the first bad one."""
    sums = meta.get("sha256")
    if sums is None:
        log.warning("%s: meta.json has no sha256 manifest (an older checkpoint): weights are not verified", directory)
        return
    if not isinstance(sums, dict):
        raise CheckpointError(f"{directory / 'meta.json'}: 'sha256' must map file names to hex digests")
    for name, want in sorted(sums.items()):
        f = directory / name
        if not f.is_file():
            raise CheckpointError(f"checkpoint file missing: {f}")
        if file_sha256(f) != want:
            raise CheckpointError(
                f"{f} does not match its sha256 in meta.json: the file is corrupt or was modified "
                "(re-copy it; --no-verify skips this check)"
            )


def _backbone_configs(model) -> dict:
    out = {}
    vae = getattr(model.codec, "vae", None)
    if vae is not None:
        out["vae"] = {k: v for k, v in dict(vae.config).items() if not k.startswith("_")}
    enc = model.wrist_encoder
    teacher = getattr(enc, "teacher", None) if enc is not None else None
    if teacher is not None and teacher.kind == "hf":
        out["teacher"] = teacher.backbone.config.to_dict()
    return out


def _without_pretrained_paths(cfg):
    """Weights come from the checkpoint, so nothing is re-read from the original local paths."""
    w = cfg.wrist
    return dataclasses.replace(
        cfg,
        video=dataclasses.replace(cfg.video, pretrained_path=None),
        codec=dataclasses.replace(cfg.codec, pretrained_path=None),
        wrist=dataclasses.replace(w, teacher=dataclasses.replace(w.teacher, pretrained_path=None, weights_path=None)),
    )


class CheckpointMixin:
    def save_pretrained(self, directory: str | os.PathLike) -> Path:
        """Write the checkpoint atomically (a temporary directory renamed into place)."""
        out = Path(directory)
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
        state = {k: v.detach().contiguous().cpu() for k, v in self.state_dict().items()}
        save_file(state, str(tmp / "model.safetensors"), metadata={"format": "pt"})
        _write_json(tmp / "config.json", self.cfg.to_dict())
        _write_json(
            tmp / "meta.json",
            {"format": FORMAT, "version": VERSION, "deployed": self.deployed, "backbone_configs": _backbone_configs(self)},
        )
        if self.norm_stats is not None:
            _write_json(tmp / "norm_stats.json", self.norm_stats)
        record_sha256(tmp, ["model.safetensors"])
        if out.exists():
            old = out.with_name(f".{out.name}.old")
            os.replace(out, old)
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
        return out

    @classmethod
    def from_pretrained(
        cls, directory: str | os.PathLike, map_location: str | torch.device = "cpu", *, verify: bool = True
    ):
        """Load a checkpoint; `verify=False` skips the sha256 check of the weight files."""
        from futureduet.configs.schema import ConfigError, FutureDuetConfig

        d = Path(directory)
        if not d.is_dir():
            raise CheckpointError(f"checkpoint directory not found: {d}")
        meta = read_json_object(d / "meta.json", CheckpointError)
        if meta.get("format") != FORMAT:
            raise CheckpointError(f"{d / 'meta.json'}: not a FutureDuet checkpoint (format={meta.get('format')!r})")
        if meta.get("version") != VERSION:
            raise CheckpointError(f"{d / 'meta.json'}: unsupported checkpoint version {meta.get('version')!r}")
        try:
            cfg = FutureDuetConfig.from_dict(read_json_object(d / "config.json", CheckpointError)).validate()
        except (ConfigError, TypeError) as e:
            raise CheckpointError(f"{d / 'config.json'}: {e}") from None
        model = _build(cls, _without_pretrained_paths(cfg), meta.get("backbone_configs", {}))
        if meta.get("deployed"):
            model = model.deploy(inplace=True)
        weights = d / "model.safetensors"
        if not weights.is_file():
            raise CheckpointError(f"checkpoint file missing: {weights}")
        if verify:
            verify_sha256(d, meta)
        try:
            state = load_file(str(weights), device=str(map_location))
        except Exception as e:  # noqa: BLE001 -- safetensors raises its own error types for truncated/corrupt files
            raise CheckpointError(f"{weights} could not be read ({type(e).__name__}: {e})") from None
        _load_strict(model, state, weights)
        model.cfg = cfg
        if (d / "norm_stats.json").is_file():
            model.norm_stats = _read_norm_stats(d / "norm_stats.json")
        return model


def _read_norm_stats(path: Path) -> dict:
    from futureduet.data.normalization import Normalizer, NormStatsError

    data = read_json_object(path, CheckpointError)
    try:
        Normalizer.from_dict(data)  # the same checks the policy applies (finite, std >= 0, ...)
    except NormStatsError as e:
        raise CheckpointError(f"{path}: {e}") from None
    return data


def _build(cls, cfg, backbone_configs: dict):
    model = cls(cfg)
    if "vae" in backbone_configs:
        from diffusers import AutoencoderKLWan

        model.codec.vae = AutoencoderKLWan.from_config(backbone_configs["vae"])
        model.codec.vae.requires_grad_(False)
        vc = model.codec.vae.config
        if len(vc.latents_mean) == vc.z_dim:
            model.codec.latents_mean = torch.tensor(vc.latents_mean, dtype=torch.float32).view(1, -1, 1, 1, 1)
            model.codec.latents_std = torch.tensor(vc.latents_std, dtype=torch.float32).view(1, -1, 1, 1, 1)
    if "teacher" in backbone_configs and model.wrist_encoder is not None:
        from transformers import VJEPA2Config, VJEPA2Model

        t = model.wrist_encoder.teacher
        t.backbone = VJEPA2Model(VJEPA2Config.from_dict(backbone_configs["teacher"]))
        t.backbone.requires_grad_(False).eval()
    return model


def _load_strict(model, state: dict, path: Path) -> None:
    own = model.state_dict()
    missing = sorted(set(own) - set(state))
    unexpected = sorted(set(state) - set(own))
    if missing or unexpected:
        raise CheckpointError(
            f"{path} does not match its config: {len(missing)} missing keys {missing[:5]}, "
            f"{len(unexpected)} unexpected keys {unexpected[:5]}"
        )
    for k, v in state.items():
        if own[k].shape != v.shape:
            raise CheckpointError(f"{path}: '{k}' has shape {tuple(v.shape)}, the config builds {tuple(own[k].shape)}")
        if not torch.isfinite(v).all() and v.is_floating_point():
            raise CheckpointError(f"{path}: '{k}' holds NaN or inf values")
    model.load_state_dict(state, strict=True)
