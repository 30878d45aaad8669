"""A hand-written pushing policy for :class:`~hide.agents.arm.push_env.ArmPushEnv` (demonstrations, baselines,
tests, benchmarks).

It needs only what the controller layer sees: the cube relative to the end effector and the end
effector's height (both in :data:`~hide.agents.arm.push_env.ARM_OBSERVATION`) and the target relative to the
cube (the subgoal). :meth:`ScriptedPusher.act_relative` is the policy; :meth:`ScriptedPusher.act` reads
those quantities from an env, :meth:`ScriptedPusher.act_observation` from an observation vector.

Strategy — closed-loop pushing along the current cube → target line ``u``:

* **push**: the end effector is behind the cube (past its back face along ``−u``), within a cube's
  half width of the line, and low: advance along ``u`` at a speed that falls with the distance left
  (full speed far away, slow at the end so the cube stops on the target), while a lateral term keeps
  the contact on the line through the cube's centre; the line is recomputed every step, so a cube that
  drifts or turns is steered back instead of abandoned;
* **slide**: low and behind the back face but off the line: move straight to the approach point
  ``BEHIND`` behind the cube on the line — the segment stays behind the back face, so it cannot touch
  the cube, and it avoids a lift;
* **reposition**: anywhere else (beside or in front of the cube): lift to ``SAFE_HEIGHT`` (above the
  5 cm cube and the 3 cm obstacles), travel over the approach point, descend. The height aimed at falls
  *continuously* from ``SAFE_HEIGHT`` to ``PUSH_HEIGHT`` as the end effector closes in on the approach
  point (between ``2·DESCEND_AT`` and ``DESCEND_AT`` from it): a policy that imitates the pusher cannot
  fit a jump there, and the first pusher's step from "hold the height" to "descend" at one radius made
  cloned policies hover on that radius forever (a fixed point of the averaged actions).

(Speeds: robosuite's OSC moves the end effector only ~a quarter of the commanded 5 cm per step, so a
push command of 1 advances the cube ~1 cm per step.)
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from torch import nn

from hide.agents.arm.push_env import ARM_OBSERVATION, ARM_OBSERVATION_SLICES, CUBE_HALF_SIZE, OSC_DELTA
from hide.configs import config_from_dict
from hide.interface import ActionSpec, InterfaceSpec, ObservationField, SubgoalSpec, TensorSpec

BEHIND = CUBE_HALF_SIZE + 0.025
"""Approach point: this far behind the cube centre (the fingers are ~1 cm wide)."""
PUSH_HEIGHT = 0.03
"""End-effector site height while pushing (the fingertips are ~1 cm below the site; the cube is 5 cm tall)."""
SAFE_HEIGHT = 0.09
"""Travel height when repositioning: clears the cube (5 cm) and the obstacles (3 cm)."""
LOW = PUSH_HEIGHT + 0.02
"""Below this height the end effector counts as low (pushing or sliding)."""
ON_LINE = CUBE_HALF_SIZE - 0.005
"""Pushing continues while the end effector is within this of the line through the cube's centre."""
BACK_FACE = CUBE_HALF_SIZE + 0.012
"""The end effector is *behind* the cube when it is at least this far behind its centre along the line."""
DESCEND_AT = 0.008
"""Within this of the approach point (horizontally) the end effector aims at ``PUSH_HEIGHT``; beyond twice
this at ``SAFE_HEIGHT``; linearly in between."""
ARRIVED = 0.003
"""Within this of the target (m) the pusher stops pushing and holds."""


_EEF_HEIGHT = ARM_OBSERVATION_SLICES["eef_height"]
_CUBE_REL = ARM_OBSERVATION_SLICES["cube_rel_pos"]


class ScriptedPusher:
    """Push the cube toward ``target`` (table-frame xy; default: the env's goal).

    ``gain`` converts a position error (m) to an action (``a = gain · error / OSC_DELTA``, clipped);
    ``push_speed`` is the push command far from the target, ``slow_at`` the distance (m) below which
    it falls linearly (to a quarter of it at the target).
    """

    def __init__(self, target: np.ndarray | None = None, gain: float = 1.5, push_speed: float = 1.0,
                 slow_at: float = 0.03, lateral_gain: float = 3.0) -> None:
        self.target = None if target is None else np.asarray(target, dtype=np.float64)
        self.gain = float(gain)
        self.push_speed = float(push_speed)
        self.slow_at = float(slow_at)
        self.lateral_gain = float(lateral_gain)

    # --- front ends ---------------------------------------------------------------------------------
    def act(self, env: Any) -> np.ndarray:
        """The next action for ``env`` (an :class:`~hide.agents.arm.push_env.ArmPushEnv`, unwrapped)."""
        eef = env.eef_pos
        cube = env.cube_xy
        target = env.goal if self.target is None else self.target
        return self.act_relative(eef[0:2] - cube, float(eef[2]), target - cube)

    def act_observation(self, observation: np.ndarray, to_target: np.ndarray) -> np.ndarray:
        """The next action from the controller's own inputs: an observation vector
        (:data:`~hide.agents.arm.push_env.ARM_OBSERVATION`) and the target relative to the cube."""
        o = np.asarray(observation, dtype=np.float64)
        return self.act_relative(-o[_CUBE_REL][0:2], float(o[_EEF_HEIGHT][0]), np.asarray(to_target, np.float64))

    def act_observations(self, observations: np.ndarray, to_targets: np.ndarray) -> np.ndarray:
        """:meth:`act_observation` for a batch: observations ``(N, 40)``, targets relative to the cube
        ``(N, 2)`` → actions ``(N, 3)`` (labels for cloning the pusher on any state a learner visits)."""
        o = np.asarray(observations, dtype=np.float64)
        return self.act_batch(-o[:, _CUBE_REL][:, 0:2], o[:, _EEF_HEIGHT][:, 0], to_targets)

    # --- the policy -----------------------------------------------------------------------------------
    def _toward(self, delta: np.ndarray) -> np.ndarray:
        return np.clip(self.gain * np.asarray(delta) / OSC_DELTA, -1.0, 1.0)

    def act_relative(self, rel_xy: np.ndarray, height: float, to_target: np.ndarray) -> np.ndarray:
        """Action from the end effector relative to the cube (xy, m), its height above the table (m) and
        the target relative to the cube (xy, m)."""
        return self.act_batch(np.asarray(rel_xy, np.float64)[None], np.array([height], np.float64),
                              np.asarray(to_target, np.float64)[None])[0]

    def act_batch(self, rel_xy: np.ndarray, height: np.ndarray, to_target: np.ndarray) -> np.ndarray:
        """:meth:`act_relative` on ``N`` rows at once (``(N, 2)``, ``(N,)``, ``(N, 2)`` → ``(N, 3)``): every
        rule is evaluated and the first that applies, in the order of the module docstring, wins."""
        rel = np.asarray(rel_xy, dtype=np.float64).reshape(-1, 2)
        h = np.asarray(height, dtype=np.float64).reshape(-1)
        to = np.asarray(to_target, dtype=np.float64).reshape(-1, 2)
        dist = np.linalg.norm(to, axis=1)
        u = to / np.maximum(dist, 1e-12)[:, None]
        n = np.stack([-u[:, 1], u[:, 0]], axis=1)
        along, across = np.sum(rel * u, axis=1), np.sum(rel * n, axis=1)
        approach = -BEHIND * u
        low = h < LOW
        z_hold = np.clip(self.gain * (PUSH_HEIGHT - h) / OSC_DELTA, -1.0, 1.0)
        toward = self._toward(approach - rel)

        # push: behind the cube, on the line, low — advance (slowing near the target), steer onto the
        # line, and close a gap to the back face before pushing on
        speed = self.push_speed * np.minimum(1.0, 0.25 + 0.75 * dist / self.slow_at)
        lateral = np.clip(self.lateral_gain * (-across) / OSC_DELTA, -0.6, 0.6)
        gap = np.where(along < -BEHIND, np.maximum(0.0, -BEHIND - along), 0.0)
        push_xy = (speed + np.clip(self.gain * gap / OSC_DELTA, 0.0, 0.5))[:, None] * u + lateral[:, None] * n
        push = np.clip(np.column_stack([push_xy, z_hold]), -1.0, 1.0)
        to_approach_low = np.column_stack([toward, z_hold])      # slide low behind the cube
        # repositioning: the height aimed at falls from SAFE_HEIGHT to PUSH_HEIGHT near the approach point
        ramp = np.clip(np.linalg.norm(rel - approach, axis=1) / DESCEND_AT - 1.0, 0.0, 1.0)
        aim = PUSH_HEIGHT + (SAFE_HEIGHT - PUSH_HEIGHT) * ramp
        lift = np.zeros_like(push)                                # straight up: nothing is above the arm
        lift[:, 2] = np.clip(self.gain * (aim + 0.01 - h) / OSC_DELTA, 0.3, 1.0)
        travel = np.column_stack([toward, np.clip(self.gain * (aim - h) / OSC_DELTA, -1.0, 1.0)])
        hold = np.zeros_like(push)                                # at the target: back off a little upward
        hold[:, 2] = np.clip(self.gain * (LOW - h) / OSC_DELTA, 0.0, 0.3)

        rules = [
            (dist < ARRIVED, hold),
            (low & (along <= -CUBE_HALF_SIZE - 0.003) & (np.abs(across) < ON_LINE), push),
            (low & (along < -BACK_FACE), to_approach_low),
            ((ramp > 0) & (h < aim - 0.01), lift),
        ]
        return np.select([cond[:, None] for cond, _ in rules], [action for _, action in rules], default=travel)


# --- the pusher as a controller layer ----------------------------------------------------------------

@dataclass(frozen=True)
class PusherConfig:
    """The hand-written pusher as a controller layer (``controller/arm-pusher``): its gains and its interface.

    It has no weights; its inputs are the arm controller's (:data:`~hide.agents.arm.push_env.ARM_OBSERVATION` and a
    subgoal relative to the cube), so it takes the learned arm controller's seat unchanged."""

    gain: float = 1.5
    push_speed: float = 1.0
    slow_at: float = 0.03
    lateral_gain: float = 3.0
    horizon: int = 40
    goal_threshold: float = 0.00625
    """Reach test of a subgoal (m), as the learned arm controller."""
    goal_bound: float = 0.35
    """Subgoals it can handle (± m): the pusher is not trained, it pushes toward any point on the table."""
    control_period: float = 0.05
    cell_size: float = 0.05
    footprint_radius: float = 0.025

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> PusherConfig:
        """Rebuild from :meth:`to_dict`; unknown keys raise ``ValueError`` naming them."""
        return config_from_dict(cls, data)


class PusherController(nn.Module):
    """:class:`ScriptedPusher` behind the controller-layer protocol (``act(obs, goal)``, ``interface()``)."""

    LAYER_TYPE = "hide.controller.scripted_pusher"

    def __init__(self, config: PusherConfig | None = None) -> None:
        super().__init__()
        self.config = c = config or PusherConfig()
        self._pusher = ScriptedPusher(gain=c.gain, push_speed=c.push_speed, slow_at=c.slow_at,
                                      lateral_gain=c.lateral_gain)

    def act(self, obs: Any, goal: Any) -> np.ndarray:
        """The action for an observation (40,) and a subgoal relative to the cube (2,); batched ``(B, ·)`` too."""
        o, g = np.asarray(obs, np.float64), np.asarray(goal, np.float64)
        if o.ndim == 1:
            return self._pusher.act_observation(o, g).astype(np.float32)
        return self._pusher.act_observations(o, g).astype(np.float32)

    def interface(self) -> InterfaceSpec:
        c = self.config
        obs_dim = sum(size for _, size in ARM_OBSERVATION)
        bound = float(c.goal_bound)
        return InterfaceSpec(
            kind="controller", body="arm",
            subgoal=SubgoalSpec(dims=("x", "y"), frame="relative", units="m", bounds=((-bound, bound), (-bound, bound)),
                                threshold=c.goal_threshold),
            inputs=(TensorSpec("observation", (obs_dim,), "float32", "proprioceptive observation, laid out as "
                               "`observation`"),
                    TensorSpec("goal", (2,), "float32", "subgoal (relative to the cube, m)")),
            outputs=(TensorSpec("action", (3,), "float32", "end-effector position delta in [-1, 1]"),),
            observation=tuple(ObservationField(n, s) for n, s in ARM_OBSERVATION),
            action=ActionSpec(dim=3, low=-1.0, high=1.0), control_period=c.control_period, horizon=c.horizon,
            extra={"policy": "scripted pusher (agents/arm/scripted.py)", "learned": False, "cell_size": c.cell_size,
                   "footprint_radius": c.footprint_radius},
        )
