"""A joint-space PD controller as a controller layer (``controller/reacher3d-pd``): no weights, no learning.

``τ = clip(kp · g − kd · q̇, −1, 1)`` for a subgoal ``g`` relative to the current configuration (rad) and the
joint velocities ``q̇`` read from the proprioception (``q``, ``q̇``; :data:`hide.agents.bodies.reacher3.SPEC`). It sits
in the learned reacher controller's seat with the same interface, so the planners — learned and classical —
can be compared under one controller that is not the thing being trained. Obstacle-blind, like the learned one.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from torch import nn

from hide.agents.bodies.reacher3 import JOINT_NAMES, SPEC
from hide.configs import config_from_dict
from hide.interface import ActionSpec, InterfaceSpec, SubgoalSpec, TensorSpec


@dataclass(frozen=True)
class JointPDConfig:
    """Gains and the interface of :class:`JointPDController`."""

    kp: float = 3.0
    kd: float = 0.8
    horizon: int = 25
    """Steps per subgoal (0.5 s at 0.02 s per step)."""
    goal_threshold: float = 0.1
    """Reach test of a subgoal (rad, ∞-norm)."""
    goal_bound: float = 1.6
    """Subgoals it handles (± rad per joint)."""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> JointPDConfig:
        return config_from_dict(cls, data)

class JointPDController(nn.Module):
    """The PD law behind the controller-layer protocol (``act(obs, goal)``, ``interface()``)."""

    LAYER_TYPE = "hide.controller.joint_pd"

    def __init__(self, config: JointPDConfig | None = None) -> None:
        super().__init__()
        self.config = config or JointPDConfig()

    def act(self, obs: Any, goal: Any) -> np.ndarray:
        """Torques (3,) for proprioception (6,) = (q, q̇) and a relative joint subgoal (3,); batched (B, ·) too."""
        o, g = np.asarray(obs, np.float64), np.asarray(goal, np.float64)
        qvel = o[..., 3:6]
        return np.clip(self.config.kp * g - self.config.kd * qvel, -1.0, 1.0).astype(np.float32)

    def interface(self) -> InterfaceSpec:
        c = self.config
        b = float(c.goal_bound)
        return InterfaceSpec(
            kind="controller", body=SPEC.name,
            subgoal=SubgoalSpec(dims=JOINT_NAMES, frame="relative", units="rad", bounds=((-b, b),) * 3,
                                threshold=c.goal_threshold),
            inputs=(TensorSpec("observation", (SPEC.obs_dim,), "float32", "joint angles and velocities"),
                    TensorSpec("goal", (3,), "float32", "joint subgoal relative to the configuration (rad)")),
            outputs=(TensorSpec("action", (3,), "float32", "joint torques in [-1, 1]"),),
            observation=SPEC.observation_fields(), action=ActionSpec(3, -1.0, 1.0),
            control_period=SPEC.control_period, horizon=c.horizon,
            extra={"policy": "joint PD (controllers/joint_pd.py)", "learned": False},
        )
