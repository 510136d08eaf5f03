"""RoboTwin 2.0 policy module for FutureDuet: `get_model(usr_args)`, `eval(TASK_ENV, model, obs)`,
`reset_model(model)` (RoboTwin's deploy API; see docs/deployment.md for installing it into a
RoboTwin checkout with `python -m futureduet.eval.robotwin.install`).

RoboTwin's `script/eval_policy.py` calls, per episode:

    reset_model(model)
    while TASK_ENV.take_action_cnt < TASK_ENV.step_lim:
        observation = TASK_ENV.get_obs()
        eval(TASK_ENV, model, observation)
        if TASK_ENV.eval_success: break

Observation mapping (docs/interfaces.md):
    observation["observation"]["head_camera"]["rgb"]   -> observation/image
    observation["observation"]["left_camera"]["rgb"]   -> observation/wrist_image_left
    observation["observation"]["right_camera"]["rgb"]  -> observation/wrist_image_right
    observation["joint_action"]["vector"]              -> observation/state  (14-D for aloha-agilex)
    TASK_ENV.get_instruction()                         -> prompt
Each `eval` call plans one chunk and executes its first `replan_steps` actions (24 of 32 in the
paper's protocol) with `TASK_ENV.take_action(a, action_type="qpos")`, feeding every intermediate
frame to the policy's history (`observe`), and stops early on success or the step limit. The
chunk is executed by `futureduet.client.ActionChunkBroker`, the executor every client shares.

usr_args (deploy_policy.yml + eval.sh overrides):
    server: ws://HOST:PORT   # use a running `futureduet serve` (recommended: RoboTwin's env keeps
                             # its own torch/CUDA; this module then needs only websockets+msgpack)
    api_key: KEY             # optional
    checkpoint: DIR          # or load the checkpoint in-process (needs futureduet + torch here)
    device: cuda             # in-process only
    replan_steps: 24         # default: the checkpoint's metadata['replan_steps'] (as every client)
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from futureduet.client import ActionChunkBroker, fit_observation, replan_steps_from

log = logging.getLogger("futureduet.robotwin")

CAMERA_TO_POLICY_KEY = {
    "head_camera": "observation/image",
    "left_camera": "observation/wrist_image_left",
    "right_camera": "observation/wrist_image_right",
}


@dataclass
class FutureDuetRoboTwin:
    """What `get_model` returns: the policy (local or remote) and the chunk executor over it."""

    policy: Any
    replan_steps: int
    input_spec: dict
    stats: dict = field(default_factory=lambda: {"plans": 0, "actions": 0, "observes": 0})
    broker: ActionChunkBroker = field(init=False)

    def __post_init__(self) -> None:
        self.broker = ActionChunkBroker(self.policy, self.replan_steps)

    def encode(self, observation: dict, prompt: str | None) -> dict:
        return encode_obs(observation, prompt, self.input_spec)


def encode_obs(observation: dict, prompt: str | None, input_spec: dict) -> dict:
    """RoboTwin observation dict -> policy-level observation fitted to the input spec."""
    cams = observation["observation"]
    obs: dict[str, Any] = {}
    for cam, key in CAMERA_TO_POLICY_KEY.items():
        if key in input_spec:
            if cam not in cams:
                raise KeyError(
                    f"RoboTwin observation has no '{cam}' (needed for {key}); cameras: {sorted(cams)}"
                )
            obs[key] = np.asarray(cams[cam]["rgb"], dtype=np.uint8)
    obs["observation/state"] = np.asarray(observation["joint_action"]["vector"], dtype=np.float32)
    if prompt is not None:
        obs["prompt"] = str(prompt)
    want = input_spec.get("observation/state", {}).get("shape")
    if want is not None and list(obs["observation/state"].shape) != list(want):
        raise ValueError(
            f"joint_action vector has shape {list(obs['observation/state'].shape)}, the checkpoint expects "
            f"observation/state {want}: is this the embodiment it was trained on?"
        )
    return fit_observation(obs, input_spec)


def get_model(usr_args: dict) -> FutureDuetRoboTwin:
    usr_args = dict(usr_args or {})
    server, checkpoint = usr_args.get("server"), usr_args.get("checkpoint")
    if bool(server) == bool(checkpoint):
        raise ValueError(
            "deploy_policy.yml must set exactly one of 'server' (ws://...) or 'checkpoint' (a directory)"
        )
    if server:
        from futureduet.client import RemotePolicy

        policy = RemotePolicy(str(server), api_key=usr_args.get("api_key"), connect_timeout=120)
    else:
        from futureduet.policy import Policy

        # Native camera sizes are sent as they are; the policy resizes them with the training rule.
        policy = Policy.from_pretrained(checkpoint, device=usr_args.get("device"), any_image_size=True)
    md = policy.metadata
    spec = md["input_spec"]
    missing = [k for k in CAMERA_TO_POLICY_KEY.values() if k not in spec]
    if missing:
        raise ValueError(
            f"the checkpoint does not take {missing}: RoboTwin needs a bimanual (two-wrist) model"
        )
    override = usr_args.get("replan_steps")  # YAML null / an eval.sh override string
    replan = replan_steps_from(md, int(override) if override not in (None, "", "null", "None") else None)
    log.info(
        "FutureDuet for RoboTwin: %s, replan every %d of %s actions",
        md.get("config_name"),
        replan,
        md["action_shape"],
    )
    return FutureDuetRoboTwin(policy=policy, replan_steps=replan, input_spec=spec)


def _done(TASK_ENV) -> bool:
    if getattr(TASK_ENV, "eval_success", False):
        return True
    limit = getattr(TASK_ENV, "step_lim", None)
    return limit is not None and getattr(TASK_ENV, "take_action_cnt", 0) >= limit


def eval(TASK_ENV, model: FutureDuetRoboTwin, observation: dict) -> None:
    """One chunk: plan on `observation`, then execute up to `replan_steps` actions, each later
    frame observed, until the broker wants a new plan (the next `eval` call) or the episode ends."""
    broker = model.broker
    action = broker.step(model.encode(observation, TASK_ENV.get_instruction()))  # plans: a chunk is due
    model.stats["plans"] += 1
    while True:
        TASK_ENV.take_action(action, action_type="qpos")
        model.stats["actions"] += 1
        if _done(TASK_ENV) or broker.needs_plan:  # the next chunk's observation comes from RoboTwin's loop
            return
        action = broker.step(model.encode(TASK_ENV.get_obs(), None))  # observes the frame
        model.stats["observes"] += 1


def reset_model(model: FutureDuetRoboTwin) -> None:
    model.broker.reset()
