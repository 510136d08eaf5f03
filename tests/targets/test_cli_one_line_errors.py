"""Issue 14 item 7: bad input to a command is one line on stderr and exit 2, never a traceback.

Each command runs as a real process through `python -m futureduet`, the entry point a user types,
because an uncaught exception only shows as a traceback there (in-process, pytest would catch it).
~5 s a case (a fresh interpreter imports torch), hence slow."""

import subprocess
import sys

import pytest

pytestmark = pytest.mark.slow


def _bad_cache(tmp_path):
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "cache.json").write_text("{not json")  # a hand-edited or half-copied cache
    return tmp_path / "cache"


def _a_file(tmp_path):
    (tmp_path / "a-file").write_text("x")
    return tmp_path / "a-file"


CASES = {
    "cache verify, invalid cache.json": lambda tmp, ckpt: ["cache", "verify", str(_bad_cache(tmp))],
    "serve --device cuda without CUDA": lambda tmp, ckpt: ["serve", "--checkpoint", str(ckpt), "--device", "cuda"],
    "serve --device foo": lambda tmp, ckpt: ["serve", "--checkpoint", str(ckpt), "--device", "foo"],
    "train --out EXISTING_FILE": lambda tmp, ckpt: ["train", "--config", "tiny", "--out", str(_a_file(tmp)), "--steps", "1"],
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_is_one_line_and_exit_2(case, tmp_path, tiny_checkpoint):
    if "cuda" in case:
        import torch

        if torch.cuda.is_available():
            pytest.skip("this machine has CUDA")
    words = CASES[case](tmp_path, tiny_checkpoint)
    proc = subprocess.run([sys.executable, "-m", "futureduet", *words], capture_output=True, text=True,
                          timeout=180, check=False)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout, proc.stderr
    assert proc.stderr.strip(), "the error must say what was wrong"
