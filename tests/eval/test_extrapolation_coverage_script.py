"""`scripts/extrapolation_coverage.py` runs end to end and writes its coverage counts."""

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "extrapolation_coverage.py"


def test_the_coverage_script_writes_counts_for_both_trends(tmp_path):
    out = tmp_path / "coverage.json"
    subprocess.run([sys.executable, str(SCRIPT), "--out", str(out), "--repetitions", "3", "--resamples", "100"],
                   check=True, capture_output=True)
    r = json.loads(out.read_text())
    assert r["next_budget"] == 16000.0 and 0 < r["true_success_at_next_budget"] < 1
    for key in ("mean_trend", "per_task_trend"):
        c = r["coverage"][key]
        assert c["repetitions"] == 3 and 0 <= c["hits"] <= 3 and c["rate"] == c["hits"] / 3
