"""A hand-written pushing policy for :class:`~agents.arm.push_env.ArmPushEnv` (tests, benchmarks, demos).

It reads privileged state (the cube's and the end effector's table-frame positions) — a baseline and a
smoke test of the task's physics, not a controller layer. Strategy: to push the cube toward a target,
stand the end effector ``BEHIND`` metres behind the cube's centre on the line through the target;
if it is not there, lift to ``SAFE_HEIGHT`` (above the cube and the 3 cm obstacles), move over the
approach point and descend; once behind and low, push along the line, steering sideways to stay on it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.arm.push_env import CUBE_HALF_SIZE, OSC_DELTA

BEHIND = CUBE_HALF_SIZE + 0.03
"""Approach point: this far behind the cube centre (the fingers are ~1 cm wide)."""
PUSH_HEIGHT = 0.03
"""End-effector site height while pushing (the cube is 5 cm tall)."""
SAFE_HEIGHT = 0.09
"""Travel height when repositioning: clears the cube (5 cm) and the obstacles (3 cm)."""
ALIGN_TOL = 0.012
"""How far (m) from the approach line the end effector may be and still count as behind the cube."""


class ScriptedPusher:
    """Push the cube toward ``target`` (table-frame xy; default: the env's goal) with a P-law.

    ``gain`` converts a position error (m) to an action: ``a = gain · error / OSC_DELTA``, clipped.
    """

    def __init__(self, target: np.ndarray | None = None, gain: float = 1.0, push_speed: float = 0.4) -> None:
        self.target = None if target is None else np.asarray(target, dtype=np.float64)
        self.gain = float(gain)
        self.push_speed = float(push_speed)

    def _toward(self, eef: np.ndarray, point: np.ndarray) -> np.ndarray:
        return np.clip(self.gain * (point - eef) / OSC_DELTA, -1.0, 1.0)

    def act(self, env: Any) -> np.ndarray:
        """The next action for ``env`` (an :class:`ArmPushEnv`, unwrapped)."""
        eef = env.eef_pos
        cube = env.cube_xy
        target = env.goal if self.target is None else self.target
        to_target = target - cube
        dist = float(np.linalg.norm(to_target))
        if dist < 1e-6:
            return self._toward(eef, np.array([eef[0], eef[1], SAFE_HEIGHT]))
        u = to_target / dist
        approach = cube - BEHIND * u
        rel = eef[0:2] - cube
        along = float(rel @ u)              # < 0: behind the cube
        across = float(rel @ np.array([-u[1], u[0]]))
        behind = along < -CUBE_HALF_SIZE and abs(across) < ALIGN_TOL
        if behind and eef[2] < PUSH_HEIGHT + 0.02:
            # Push: advance along u and pull back onto the line through the cube centre.
            lateral = np.array([-u[1], u[0]]) * (-across)
            xy = self.push_speed * u + np.clip(self.gain * lateral / OSC_DELTA, -0.5, 0.5)
            z = np.clip(self.gain * (PUSH_HEIGHT - eef[2]) / OSC_DELTA, -1.0, 1.0)
            return np.clip(np.array([xy[0], xy[1], z]), -1.0, 1.0)
        if np.linalg.norm(eef[0:2] - approach) < ALIGN_TOL:
            return self._toward(eef, np.array([approach[0], approach[1], PUSH_HEIGHT]))  # descend
        if eef[2] < SAFE_HEIGHT - 0.01:
            return self._toward(eef, np.array([eef[0], eef[1], SAFE_HEIGHT + 0.01]))  # lift first
        return self._toward(eef, np.array([approach[0], approach[1], SAFE_HEIGHT]))  # travel
