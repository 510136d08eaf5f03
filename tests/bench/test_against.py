"""bench against: REV's package extracted beside this one, and the comparison's JSON (no timing asserted)."""

import json

import pytest

from futureduet.bench.against import main, snapshot


def test_snapshot_is_an_importable_copy_with_its_own_imports(tmp_path):
    pkg = snapshot("HEAD", tmp_path)
    text = (pkg / "models" / "futureduet.py").read_text()
    assert "from futureduet_rev.models.mot import" in text and "from futureduet.models" not in text
    assert (pkg / "__init__.py").is_file()


def test_unknown_revision_is_a_clear_error(tmp_path, capsys):
    assert main(["no-such-rev-xyz", "--out", str(tmp_path / "x.json")]) == 2
    assert "cannot extract" in capsys.readouterr().err


@pytest.mark.slow
def test_against_head_is_bitwise_equal(tmp_path):
    out = tmp_path / "ab.json"
    assert main(["HEAD", "--out", str(out), "--train-steps", "1", "--batch-size", "2", "--latency-runs", "1"]) == 0
    r = json.loads(out.read_text())
    assert r["train"]["losses_bitwise_equal"] and r["train"]["grads_bitwise_equal"]
    assert r["latency"]["deployed"]["bitwise_equal"] and r["latency"]["baseline"]["bitwise_equal"]
    assert r["train"]["rev_over_this"] > 0 and set(r["latency"]["deployed_over_baseline"]) == {"rev", "this"}
