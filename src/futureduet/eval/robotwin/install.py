"""`python -m futureduet.eval.robotwin.install ROBOTWIN_DIR [--name FutureDuet] [--server URL | --checkpoint DIR]`

Writes RoboTwin's policy folder `ROBOTWIN_DIR/policy/<name>/` (RoboTwin 2.0 layout):
    __init__.py         re-exports get_model / eval / reset_model / encode_obs
    deploy_policy.py    a two-line shim over futureduet.eval.robotwin.deploy_policy
    deploy_policy.yml   usr_args: server or checkpoint, api_key, replan_steps
    eval.sh             bash eval.sh TASK TASK_CONFIG CKPT_SETTING SEED GPU_ID
futureduet must be importable from RoboTwin's Python (`pip install --no-deps -e /path/to/futureduet`
plus `pip install websockets msgpack` for the server mode). Existing files are kept unless --force.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

INIT_PY = "from .deploy_policy import encode_obs, eval, get_model, reset_model  # noqa: F401\n"

DEPLOY_PY = '''"""FutureDuet policy for RoboTwin 2.0: the implementation lives in the futureduet package."""

from futureduet.eval.robotwin.deploy_policy import encode_obs, eval, get_model, reset_model  # noqa: F401
'''

YML = """# FutureDuet (futureduet.eval.robotwin.deploy_policy). Set exactly one of server / checkpoint.
policy_name: {name}
server: {server}
checkpoint: {checkpoint}
api_key: null
device: null
replan_steps: null   # null: the checkpoint's metadata (the RoboTwin presets publish 24 of 32, the paper's protocol)
task_name: null
task_config: null
ckpt_setting: null
seed: null
instruction_type: unseen
"""

EVAL_SH = """#!/bin/bash
# bash policy/{name}/eval.sh TASK_NAME TASK_CONFIG CKPT_SETTING SEED GPU_ID
# e.g. bash policy/{name}/eval.sh beat_block_hammer demo_clean futureduet 0 0
policy_name={name}
task_name=${{1}}
task_config=${{2}}
ckpt_setting=${{3}}
seed=${{4}}
gpu_id=${{5}}
export CUDA_VISIBLE_DEVICES=${{gpu_id}}
cd "$(dirname "$0")/../.."
PYTHONWARNINGS=ignore::UserWarning \\
python script/eval_policy.py --config policy/${{policy_name}}/deploy_policy.yml \\
    --overrides \\
    --task_name ${{task_name}} \\
    --task_config ${{task_config}} \\
    --ckpt_setting ${{ckpt_setting}} \\
    --seed ${{seed}} \\
    --policy_name ${{policy_name}}
"""


def install(
    robotwin_dir: Path,
    name: str = "FutureDuet",
    server: str | None = None,
    checkpoint: str | None = None,
    force: bool = False,
) -> Path:
    if not (robotwin_dir / "script").is_dir() or not (robotwin_dir / "policy").is_dir():
        raise FileNotFoundError(
            f"{robotwin_dir} does not look like a RoboTwin checkout (no script/ and policy/)"
        )
    if server is None and checkpoint is None:
        server = "ws://127.0.0.1:8000"
    out = robotwin_dir / "policy" / name
    out.mkdir(parents=True, exist_ok=True)
    files = {
        "__init__.py": INIT_PY,
        "deploy_policy.py": DEPLOY_PY,
        "deploy_policy.yml": YML.format(name=name, server=server or "null", checkpoint=checkpoint or "null"),
        "eval.sh": EVAL_SH.format(name=name),
    }
    for fname, text in files.items():
        path = out / fname
        if path.exists() and not force:
            print(f"keeping existing {path} (use --force to overwrite)")
            continue
        path.write_text(text)
    (out / "eval.sh").chmod(0o755)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m futureduet.eval.robotwin.install", description=__doc__.split("\n")[0]
    )
    p.add_argument("robotwin_dir", type=Path)
    p.add_argument("--name", default="FutureDuet")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--server", default=None)
    g.add_argument("--checkpoint", default=None)
    p.add_argument("--force", action="store_true")
    args = p.parse_args(argv)
    try:
        out = install(args.robotwin_dir, args.name, args.server, args.checkpoint, args.force)
    except FileNotFoundError as e:
        print(f"install: {e}", file=sys.stderr)
        return 2
    print(f"installed the FutureDuet policy folder at {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
