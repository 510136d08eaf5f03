"""Suites of the embedded benchmark: named task lists with instructions and oracle-target specs.

A suite mirrors RoboTwin 2.0's design at laptop scale: a fixed main camera, wrist camera(s),
a scripted expert per task, and a success check. `get_suite` / `get_task` raise `UnknownNameError`
listing the valid names so the command line can print them.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field

SETTINGS = ("clean", "randomized")
# Demo seeds live in [0, EVAL_SEED_BASE); evaluation seeds start at EVAL_SEED_BASE, so a policy
# is never evaluated on an initial state it was trained on.
EVAL_SEED_BASE = 1_000_000


class UnknownNameError(ValueError):
    """A suite, task or setting name that does not exist; the message lists valid names."""


def _unknown(kind: str, name: str, valid: list[str]) -> UnknownNameError:
    close = difflib.get_close_matches(name, valid, n=1)
    hint = f" Did you mean '{close[0]}'?" if close else ""
    return UnknownNameError(f"unknown {kind} '{name}'.{hint} Valid {kind}s: {', '.join(valid)}")


@dataclass(frozen=True)
class TaskSpec:
    """One task. `object_bodies` / `target` name what the oracle masks show (mask channels 0/1).

    target: ("site", name) a goal marker, ("body", name) a physical target (its subtree), or None.
    """

    name: str
    simulator: str  # "metaworld" | "robosuite"
    env_name: str
    instruction: str
    max_steps: int
    object_bodies: tuple[str, ...]
    target: tuple[str, str] | None = None


@dataclass(frozen=True)
class SuiteSpec:
    name: str
    simulator: str
    tasks: tuple[TaskSpec, ...]
    fps: int
    action_dim: int
    state_dim: int
    wrist_keys: tuple[str, ...]  # policy-level obs keys, e.g. ("observation/wrist_image",)
    description: str = ""
    extras: dict = field(default_factory=dict)

    def task(self, name: str) -> TaskSpec:
        for t in self.tasks:
            if t.name == name:
                return t
        raise _unknown("task", name, [t.name for t in self.tasks])

    @property
    def task_names(self) -> list[str]:
        return [t.name for t in self.tasks]

    @property
    def image_keys(self) -> tuple[str, ...]:
        """Policy-level image keys, main camera first."""
        return ("observation/image",) + self.wrist_keys


def _mw(name: str, instruction: str, obj: str, target: tuple[str, str] | None = None,
        max_steps: int = 200) -> TaskSpec:
    return TaskSpec(name, "metaworld", f"{name}-v3", instruction, max_steps, (obj,), target)


# Meta-World v3 tasks. Object bodies are the moving parts (the body that owns the task joint);
# expert success and step counts were measured on 10 seeds (docs/benchmark.md has full numbers).
_MW = {
    "button-press-topdown": _mw("button-press-topdown", "press the button down from the top", "button"),
    "button-press": _mw("button-press", "push the button from the front", "button"),
    "drawer-open": _mw("drawer-open", "open the drawer", "drawer_link", ("site", "goal")),
    "drawer-close": _mw("drawer-close", "close the drawer", "drawer_link", ("site", "goal")),
    "door-open": _mw("door-open", "open the door by its handle", "door_link", ("site", "goal")),
    "handle-press": _mw("handle-press", "press the handle down", "handle_link"),
    "window-open": _mw("window-open", "slide the window open", "windowb_a", ("site", "goal")),
    "push": _mw("push", "push the puck to the goal", "obj", ("site", "goal")),
    "pick-place": _mw("pick-place", "pick up the puck and place it at the goal", "obj", ("site", "goal")),
    "peg-insert-side": _mw("peg-insert-side", "insert the peg into the hole in the box", "peg",
                           ("body", "box"), max_steps=300),
    "coffee-push": _mw("coffee-push", "push the mug under the coffee machine", "obj",
                       ("site", "mug_goal")),
    # mw-wrist: parts small or hidden in the 64x64 main view (pick-out-of-hole's peg ~9 px, door-unlock's
    # lock ~17 px, button-press-wall's button behind its wall). Goal sites of door-unlock and faucet-open
    # are hidden bookkeeping markers, so those two have no target mask.
    "button-press-wall": _mw("button-press-wall", "push the button behind the wall", "button"),
    "door-unlock": _mw("door-unlock", "turn the lock of the door to unlock it", "lock_link"),
    "peg-unplug-side": _mw("peg-unplug-side", "pull the plug out of the socket", "plug1", ("site", "goal")),
    "faucet-open": _mw("faucet-open", "turn the faucet handle to open it", "faucet_link2"),
    "lever-pull": _mw("lever-pull", "pull the lever up", "lever_link1", ("site", "goal")),
    "pick-out-of-hole": _mw("pick-out-of-hole", "pick the peg out of the hole and lift it to the goal", "obj",
                            ("site", "goal")),
    "handle-pull-side": _mw("handle-pull-side", "pull the handle up from the side", "handle_link"),
    "coffee-button": _mw("coffee-button", "press the button on the coffee machine", "cmbutton"),
}

_MW_COMMON = {"simulator": "metaworld", "fps": 80, "action_dim": 4, "state_dim": 4,
              "wrist_keys": ("observation/wrist_image",)}

SUITES: dict[str, SuiteSpec] = {
    "mw-quick": SuiteSpec(
        name="mw-quick",
        tasks=tuple(_MW[n] for n in ("button-press-topdown", "drawer-close", "handle-press", "push")),
        description="4 short Meta-World tasks for `make demo` and the tests",
        **_MW_COMMON,
    ),
    "mw10": SuiteSpec(
        name="mw10",
        tasks=tuple(_MW[n] for n in (
            "button-press-topdown", "button-press", "drawer-open", "drawer-close", "door-open",
            "handle-press", "window-open", "pick-place", "peg-insert-side", "coffee-push")),
        description="10 Meta-World tasks, several needing precise terminal interaction",
        **_MW_COMMON,
    ),
    "mw-wrist": SuiteSpec(
        name="mw-wrist",
        tasks=tuple(_MW[n] for n in (
            "drawer-open", "button-press-wall", "door-unlock", "peg-unplug-side", "faucet-open", "lever-pull",
            "pick-out-of-hole", "handle-pull-side", "coffee-button")),
        description="Meta-World tasks whose part is small or hidden in the main view (the wrist-study screen)",
        **_MW_COMMON,
    ),
}


def _register_bimanual() -> None:
    # Kept in its own function so the robosuite task table sits beside the Meta-World one.
    def rs(name: str, env_name: str, instruction: str, obj: str, target=None, max_steps: int = 250):
        return TaskSpec(name, "robosuite", env_name, instruction, max_steps, (obj,), target)

    SUITES["bimanual"] = SuiteSpec(
        name="bimanual",
        simulator="robosuite",
        tasks=(
            rs("two-arm-lift", "TwoArmLift", "lift the pot with both arms by its two handles", "pot_root"),
            rs("two-arm-handover", "TwoArmHandover",
               "pick up the hammer with one arm and hand it over to the other", "hammer_root",
               max_steps=350),  # expert: 130-300 steps (mean 158), a regrasp needs the margin
            rs("two-arm-peg-in-hole", "TwoArmPegInHole",
               "bring the peg and the hole together and insert the peg", "peg_main", ("body", "hole_main"),
               max_steps=300),
        ),
        fps=20,
        action_dim=14,
        state_dim=14,
        wrist_keys=("observation/wrist_image_left", "observation/wrist_image_right"),
        description="robosuite two-arm Panda tasks with a main camera and both wrist cameras",
    )


_register_bimanual()


def get_suite(name: str) -> SuiteSpec:
    if name not in SUITES:
        raise _unknown("suite", name, list(SUITES))
    return SUITES[name]


def check_setting(setting: str) -> str:
    if setting not in SETTINGS:
        raise _unknown("setting", setting, list(SETTINGS))
    return setting


def select_tasks(suite: SuiteSpec, names: list[str] | None) -> list[TaskSpec]:
    """All tasks of a suite, or the named subset (each name checked, unknown ones listed)."""
    if not names:
        return list(suite.tasks)
    return [suite.task(n) for n in names]


def resolve_run(suite_name: str, setting: str, task_names, episodes: int) -> tuple[SuiteSpec, list[TaskSpec]]:
    """The checks every suite run starts with (demos and eval alike): suite, setting, task subset
    and episode count, each rejected with the valid choices listed."""
    suite = get_suite(suite_name)
    check_setting(setting)
    tasks = select_tasks(suite, list(task_names))
    if episodes < 1:
        raise ValueError("--episodes must be >= 1")
    return suite, tasks


def dataset_key(policy_key: str) -> str:
    """Policy obs key -> dataset feature key (docs/interfaces.md)."""
    table = {
        "observation/image": "observation.images.main",
        "observation/wrist_image": "observation.images.wrist",
        "observation/wrist_image_left": "observation.images.wrist_left",
        "observation/wrist_image_right": "observation.images.wrist_right",
        "observation/state": "observation.state",
    }
    return table[policy_key]
