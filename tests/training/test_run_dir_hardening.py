"""Run-directory hardening (issue 14): a copied run resumes, export temporaries are cleaned on the
next start, a corrupt checkpoint is refused by its sha256, `--out FILE` and `--resume` parse
cleanly."""

import shutil
import warnings

from training_helpers import train_args

from futureduet.training.checkpointing import clean_stale
from futureduet.training.cli import main, parse_args


def test_copied_run_resumes_and_stale_export_temporaries_are_removed(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(train_args(run, "--steps", 2, "--save-every", 1, "--stop-at", 1)) == 0
    copy = tmp_path / "moved"
    shutil.copytree(run, copy)
    # What a kill inside save_pretrained(RUN/deployed) leaves: its staging dir and the old export.
    for name in (".deployed.k2j4x9", ".deployed.old"):
        (copy / name).mkdir()
        (copy / name / "model.safetensors").write_bytes(b"partial")
    assert main(train_args(copy, "--steps", 2, "--save-every", 1, "--resume")) == 0, capsys.readouterr().err
    assert (copy / "checkpoints" / "step_00000002").is_dir()
    assert not [p.name for p in copy.iterdir() if p.name.startswith(".deployed.")]


def test_corrupt_training_checkpoint_is_refused_on_resume(tmp_path, capsys):
    run = tmp_path / "run"
    assert main(train_args(run, "--steps", 2, "--save-every", 1, "--stop-at", 1)) == 0
    w = run / "checkpoints" / "step_00000001" / "model.safetensors"
    data = bytearray(w.read_bytes())
    data[len(data) // 2] ^= 0x10
    w.write_bytes(bytes(data))
    assert main(train_args(run, "--steps", 2, "--resume")) == 2
    assert "sha256" in capsys.readouterr().err


def test_clean_stale_keeps_the_deployed_model(tmp_path):
    ckpts = tmp_path / "checkpoints"
    for d in (ckpts / ".tmp-step_00000004.ab", ckpts / "step_00000002", tmp_path / "deployed",
              tmp_path / ".deployed.x1"):
        d.mkdir(parents=True)
    clean_stale(ckpts)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoints", "deployed"]
    assert [p.name for p in ckpts.iterdir()] == ["step_00000002"]


def test_out_that_is_a_file_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(train_args(f, "--steps", 1)) == 2
    assert "is not a directory" in capsys.readouterr().err


def test_resume_parses_without_tyro_warnings(tmp_path):
    run = tmp_path / "run"
    assert main(train_args(run, "--steps", 1, "--no-export-deployed")) == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # tyro warned that eval_tasks' default was a list
        cfg = parse_args(["--out", str(run), "--resume"])
    assert cfg.eval_tasks == () and cfg.resume
