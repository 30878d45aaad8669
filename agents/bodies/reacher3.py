"""The 3-DoF reacher: an arm on a pedestal with a base yaw, a shoulder pitch and an elbow pitch (paper Fig. 4c).

Geometry (metres): a pedestal (cylinder r 0.05, top at z 0.5) on the floor; the shoulder at z 0.6.
Joint ``q1`` turns the whole arm about z (range ±π); ``q2`` pitches the upper arm (0 = horizontal, + up,
from −0.5 to 2.0 rad: past vertical, leaning back); ``q3`` bends the elbow (±150°). Upper arm and forearm
are capsules of 0.5 m (radii 0.04, 0.035); sites ``elbow`` and ``tip`` mark the points whose targets Fig. 4c
draws (green and yellow spheres).

Dynamics: torque motors (gear 2 N·m, ``ctrlrange [−1, 1]``) on damped joints (damping 0.5, armature 0.05),
gravity compensated on the arm bodies (``gravcomp``; the controller learns reaching, not gravity), RK4 at
0.01 s, ``frame_skip`` 2 → 0.02 s per action.

Contacts: the arm's geoms have ``contype=1, conaffinity=0``, floor, pedestal and obstacles ``contype=0,
conaffinity=1``: MuJoCo tests arm ↔ world pairs only, never link ↔ link (the joint ranges keep the two
links apart). The same model, with every world geom's ``margin`` set, is what
:mod:`hide.agents.reacher3d.cspace` queries to map obstacles into occupied voxels of the joint space.

Proprioception: joint angles and velocities ``(q1, q2, q3, q̇1, q̇2, q̇3)``; the configuration itself is also
the planner's position (the joint map is the planner's grid).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from hide.agents.bodies.base import BodySpec

TIMESTEP = 0.01
FRAME_SKIP = 2
SHOULDER_HEIGHT = 0.6
PEDESTAL_TOP = 0.5
UPPER_LENGTH = 0.5
FORE_LENGTH = 0.5
JOINT_LOW = (-math.pi, -0.5, -2.618)
JOINT_HIGH = (math.pi, 2.0, 2.618)
JOINT_NAMES = ("q1", "q2", "q3")
GRID_SHAPE = (16, 12, 15)
"""Voxels of the joint-space map along q1, q2, q3."""
GRID_CELL_SIZES = tuple((hi - lo) / n for lo, hi, n in zip(JOINT_LOW, JOINT_HIGH, GRID_SHAPE, strict=True))
"""One voxel of the joint-space map, rad per axis (0.393, 0.208, 0.349)."""

SPEC = BodySpec(
    name="reacher3",
    observation=(("q", 3), ("qvel", 3)),
    action_dim=3, action_low=-1.0, action_high=1.0,
    control_period=TIMESTEP * FRAME_SKIP, timestep=TIMESTEP, frame_skip=FRAME_SKIP, integrator="RK4",
)


@dataclass(frozen=True)
class Obstacle:
    """A static box in the workspace: centre and half sizes (m), axis-aligned."""

    centre: tuple[float, float, float]
    half_size: tuple[float, float, float]

    def to_dict(self) -> dict[str, list[float]]:
        return {"centre": [round(v, 4) for v in self.centre], "half_size": [round(v, 4) for v in self.half_size]}

    @classmethod
    def from_dict(cls, data: dict[str, Sequence[float]]) -> Obstacle:
        centre, half = tuple(float(v) for v in data["centre"]), tuple(float(v) for v in data["half_size"])
        if len(centre) != 3 or len(half) != 3 or not all(math.isfinite(v) for v in centre + half) or min(half) <= 0:
            raise ValueError(f"an obstacle needs a finite centre and 3 positive half sizes, got {dict(data)}")
        return cls(centre, half)  # type: ignore[arg-type]


def _fmt(values: Sequence[float]) -> str:
    return " ".join(f"{v:.6g}" for v in values)


def reacher_xml(obstacles: Sequence[Obstacle] = (), *, world_margin: float = 0.0, targets: bool = True) -> str:
    """The MJCF of the reacher among ``obstacles``; ``world_margin`` (m) is the contact margin of the world's
    geoms (the collision checker's safety distance; 0 for simulation); ``targets`` adds the two target
    markers (mocap bodies, no collision) for the elbow and tip."""
    margin = f' margin="{world_margin:.6g}"' if world_margin else ""
    boxes = "\n    ".join(
        f'<geom name="obstacle{i}" type="box" pos="{_fmt(o.centre)}" size="{_fmt(o.half_size)}" '
        f'rgba="0.75 0.3 0.25 1" contype="0" conaffinity="1"{margin}/>' for i, o in enumerate(obstacles))
    markers = """
    <body name="elbow_target" mocap="true"><geom type="sphere" size="0.04" rgba="0.2 0.85 0.3 0.7" contype="0"
      conaffinity="0"/></body>
    <body name="tip_target" mocap="true"><geom type="sphere" size="0.04" rgba="0.95 0.85 0.15 0.7" contype="0"
      conaffinity="0"/></body>""" if targets else ""
    lo, hi = JOINT_LOW, JOINT_HIGH
    return f"""<mujoco model="hide_reacher3">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="RK4"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.85 0.85 0.85" rgb2="0.7 0.7 0.7" width="256"
      height="256"/>
    <material name="floor" texture="grid" texrepeat="4 4"/>
  </asset>
  <default><joint damping="0.5" armature="0.05" limited="true"/></default>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.1" material="floor" contype="0" conaffinity="1"{margin}/>
    <geom name="pedestal" type="cylinder" pos="0 0 {PEDESTAL_TOP / 2:.6g}" size="0.05 {PEDESTAL_TOP / 2:.6g}"
      rgba="0.4 0.4 0.45 1" contype="0" conaffinity="1"{margin}/>
    {boxes}
    <body name="base" pos="0 0 {SHOULDER_HEIGHT:.6g}" gravcomp="1">
      <joint name="q1" type="hinge" axis="0 0 1" range="{lo[0]:.6g} {hi[0]:.6g}"/>
      <geom name="shoulder" type="sphere" size="0.05" rgba="0.3 0.3 0.35 1" contype="0" conaffinity="0"/>
      <body name="upper" gravcomp="1">
        <joint name="q2" type="hinge" axis="0 -1 0" range="{lo[1]:.6g} {hi[1]:.6g}"/>
        <geom name="upper" type="capsule" fromto="0.08 0 0 {UPPER_LENGTH:.6g} 0 0" size="0.04" mass="0.5"
          rgba="0.25 0.45 0.8 1" contype="1" conaffinity="0"/>
        <site name="elbow" pos="{UPPER_LENGTH:.6g} 0 0" size="0.02"/>
        <body name="fore" pos="{UPPER_LENGTH:.6g} 0 0" gravcomp="1">
          <joint name="q3" type="hinge" axis="0 -1 0" range="{lo[2]:.6g} {hi[2]:.6g}"/>
          <geom name="fore" type="capsule" fromto="0.07 0 0 {FORE_LENGTH:.6g} 0 0" size="0.035" mass="0.3"
            rgba="0.3 0.6 0.9 1" contype="1" conaffinity="0"/>
          <site name="tip" pos="{FORE_LENGTH:.6g} 0 0" size="0.02"/>
        </body>
      </body>
    </body>{markers}
  </worldbody>
  <actuator>
    <motor name="m1" joint="q1" gear="2" ctrlrange="-1 1"/>
    <motor name="m2" joint="q2" gear="2" ctrlrange="-1 1"/>
    <motor name="m3" joint="q3" gear="2" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""


def forward_kinematics(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Elbow and tip positions (..., 3) of configurations ``q`` (..., 3), closed form (matches the MJCF)."""
    q = np.asarray(q, dtype=np.float64)
    q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2]
    radial_e, z_e = UPPER_LENGTH * np.cos(q2), UPPER_LENGTH * np.sin(q2)
    radial_t = radial_e + FORE_LENGTH * np.cos(q2 + q3)
    z_t = z_e + FORE_LENGTH * np.sin(q2 + q3)
    c, s = np.cos(q1), np.sin(q1)
    elbow = np.stack([radial_e * c, radial_e * s, SHOULDER_HEIGHT + z_e], -1)
    tip = np.stack([radial_t * c, radial_t * s, SHOULDER_HEIGHT + z_t], -1)
    return elbow, tip
