"""Noise injected into the expert's executed actions while recording demos (DART).

Not in the paper or Fast-WAM (off by default: `sim demos --action-noise 0`). Why it exists: the
tiny policies fail mw-quick's push and button tasks by near misses (docs/recipe.md): the gripper
comes down a few centimetres beside the puck or button and never corrects, because clean expert
demos never show a state a few centimetres off the expert's path, nor the action that corrects
it. DART (Laskey et al., 2017, "DART: Noise Injection for Robust Imitation Learning") records
demos in which the *executed* action is the expert's plus noise, while the *label* stays the
expert's clean action at the state actually reached: the demos then cover the states around the
expert's path, each labelled with the expert's correction.

The noise is an Ornstein-Uhlenbeck process (stationary standard deviation `sigma` in action
units, correlation time `tau` steps). Correlated noise matters here: Meta-World's experts are
proportional controllers (an action of 1 moves the hand 1 cm per step, gain 10 per metre), so
white noise is corrected within a step and moves the hand by millimetres, while a bias b held
for tens of steps settles the hand about b / 10 m off target: sigma 0.2 gives offsets of ~2 cm,
the scale of the policies' misses. Each episode's noise is drawn from its demo seed, so a
dataset is reproducible.
"""

from __future__ import annotations

import math

import numpy as np


class ExecutionNoise:
    """Ornstein-Uhlenbeck noise on executed actions: `perturb(action)` -> the action to execute."""

    def __init__(self, sigma: float, tau: float, dim: int, low: float = -1.0, high: float = 1.0):
        if not math.isfinite(sigma) or sigma < 0:
            raise ValueError(f"action noise sigma must be a finite number >= 0 (got {sigma})")
        if not math.isfinite(tau) or tau <= 0:
            raise ValueError(f"action noise correlation time must be > 0 steps (got {tau})")
        self.sigma, self.tau, self.dim = float(sigma), float(tau), int(dim)
        self.low, self.high = low, high
        self._decay = math.exp(-1.0 / self.tau)
        # Innovation scale that keeps the stationary standard deviation at sigma.
        self._kick = self.sigma * math.sqrt(1.0 - self._decay ** 2)
        self._rng = np.random.default_rng(0)
        self._state = np.zeros(self.dim)

    def reset(self, seed: int) -> None:
        """A new episode: the process starts from its stationary distribution, drawn from `seed`."""
        self._rng = np.random.default_rng([int(seed), 0xDA27])
        self._state = self._rng.normal(0.0, self.sigma, self.dim)

    def perturb(self, action: np.ndarray) -> np.ndarray:
        """The executed action: `action` + the current noise, clipped to the action bounds;
        then the process advances one step."""
        out = np.clip(np.asarray(action, dtype=np.float64) + self._state, self.low, self.high)
        self._state = self._decay * self._state + self._kick * self._rng.normal(0.0, 1.0, self.dim)
        return out.astype(np.float32)
