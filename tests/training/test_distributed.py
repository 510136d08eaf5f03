"""Two CPU processes (gloo) through `accelerate launch`: different data per rank, same final weights."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from training_helpers import train_args

from futureduet.training.observe import read_metrics

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.slow
def test_two_process_gloo(tmp_path):
    run = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "accelerate.commands.launch", "--config_file",
           str(ROOT / "configs/accelerate/cpu_2proc.yaml"), "--main_process_port", "29571",
           "-m", "futureduet", "train", *train_args(run, "--steps", 3, "--save-every", 3)]
    proc = subprocess.run(cmd, capture_output=True, check=False, timeout=300, cwd=ROOT,
                          env={**__import__("os").environ, "OMP_NUM_THREADS": "1"})
    err = proc.stderr.decode()
    assert proc.returncode == 0, "\n".join(x for x in err.splitlines() if "[rank0]" in x)[-3000:] or err[-3000:]
    rows = read_metrics(run)
    assert [r["step"] for r in rows] == [1, 2, 3]
    for r in rows:
        d0, d1 = r["data_digest"]
        assert d0 != d1  # each rank trained on its own batch
    digests = [d for r in rows for d in r["data_digest"]]
    assert len(set(digests)) == len(digests)
    s = json.loads((run / "summary.json").read_text())
    assert s["world_size"] == 2
    a, b = s["rank_param_checksums"]
    assert a == b  # bitwise-identical weights after all-reduced updates
    st = json.loads((run / "checkpoints" / "step_00000003" / "trainer_state.json").read_text())
    assert st["world_size"] == 2 and st["samples_seen"] == 3 * 2 * 2
