"""`--no-progress` silences Hugging Face's progress bars too (transformers reads the switch at import)."""

import os
import subprocess
import sys

import pytest

PROBE = (
    "import sys; from futureduet.cli import quiet_hub_progress; quiet_hub_progress(sys.argv[1:]); "
    "import transformers.utils.logging as hf; print(hf.is_progress_bar_enabled())"
)


@pytest.mark.parametrize("argv, enabled", [(["--no-progress"], "False"), ([], "True")])
def test_no_progress_disables_transformers_bars(argv, enabled):
    env = {k: v for k, v in os.environ.items() if k != "HF_HUB_DISABLE_PROGRESS_BARS"}
    out = subprocess.run(
        [sys.executable, "-c", PROBE, *argv], env=env, capture_output=True, text=True, check=True
    )
    assert out.stdout.strip().splitlines()[-1] == enabled
