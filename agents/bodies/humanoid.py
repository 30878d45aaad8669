"""The humanoid: a 17-DoF biped modelled on gymnasium's ``Humanoid`` (masses, gears, joint ranges).

Geometry (capsules and spheres, density 1000 as MuJoCo's default): a torso with head and upper waist on a
free joint at z = 1.4 m; a lower waist (``abdomen_z``, ``abdomen_y``) and a pelvis (``abdomen_x``); per leg a
thigh (``hip_x``, ``hip_z``, ``hip_y``), a shin (``knee``) and a foot sphere; per arm an upper arm
(``shoulder1``, ``shoulder2``) and a lower arm with a hand (``elbow``). The left side is written as the exact
mirror image (``y → −y``) of the right: positions and polar vectors flip ``y``, hinge axes (axial vectors)
flip ``x`` and ``z`` and keep their ranges — the same joints as gymnasium's left side, whose axes and ranges
are both negated. Seventeen motors in gymnasium's order and gears (100 on the abdomen and hips, 300 on
``hip_y``, 200 on the knees, 25 on the arms), ``ctrlrange [−0.4, 0.4]``.

Integration: RK4 at 3 ms with 5 substeps (15 ms per action), as gymnasium's ``Humanoid-v5``, so
``bench/bench_env.py`` compares the two step for step.

Contacts: unlike the ball and the ant (body↔world pairs only), a biped must not walk with its legs through
each other, so the humanoid's geoms collide with each other (``contype = conaffinity = 1``; MuJoCo skips
parent–child pairs) as well as with the walls and the floor (``contype 0, conaffinity 1``).

Proprioception (45): ``z, quat(w, x, y, z), 17 joint angles, 6 free-joint velocities, 17 joint velocities`` —
``qpos[2:24]`` and ``qvel[0:23]``; the world xy ``qpos[0:2]`` goes to the planner only. A **fall** (the
humanoid's "flip") is the torso below 1.0 m (gymnasium's healthy range starts there): reported as
``info["flipped"]`` and the ``flipped`` failure cause, never terminal in evaluation.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from hide.agents.bodies.base import Binding, Body, BodySpec, assets_xml, maze_world_xml
from hide.agents.maze import Layout

TIMESTEP = 0.003
FRAME_SKIP = 5
INTEGRATOR = "RK4"
CTRL_LIMIT = 0.4
TORSO_HEIGHT = 1.4
FALL_HEIGHT = 1.0
"""The torso's height (m) below which the humanoid has fallen."""
RESET_NOISE = 0.01
"""Half width of the uniform noise on every qpos and qvel entry at reset (gymnasium's ``reset_noise_scale``)."""


@dataclass(frozen=True)
class _Hinge:
    name: str
    axis: tuple[float, float, float]
    range_deg: tuple[float, float]
    armature: float
    damping: float = 1.0
    stiffness: float = 0.0
    pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gear: float = 100.0

    def mirrored(self, name: str) -> _Hinge:
        ax, ay, az = self.axis
        px, py, pz = self.pos
        return _Hinge(name, (-ax, ay, -az), self.range_deg, self.armature, self.damping, self.stiffness,
                      (px, -py, pz), self.gear)

    def xml(self) -> str:
        return (f'<joint name="{self.name}" type="hinge" pos="{_v(self.pos)}" axis="{_v(self.axis)}" '
                f'range="{_v(self.range_deg)}" armature="{self.armature:g}" damping="{self.damping:g}" '
                f'stiffness="{self.stiffness:g}"/>')


def _v(values: tuple[float, ...]) -> str:
    return " ".join(f"{x:.6g}" for x in values)


def _mirror_point(p: tuple[float, float, float], side: float) -> tuple[float, float, float]:
    return (p[0], side * p[1], p[2])


# The right side's joints; the left side's are their mirror images (``_Hinge.mirrored``).
_ABDOMEN_Z = _Hinge("abdomen_z", (0, 0, 1), (-45, 45), 0.02, damping=5, stiffness=20, pos=(0, 0, 0.065))
_ABDOMEN_Y = _Hinge("abdomen_y", (0, 1, 0), (-75, 30), 0.02, damping=5, stiffness=10, pos=(0, 0, 0.065))
_ABDOMEN_X = _Hinge("abdomen_x", (1, 0, 0), (-35, 35), 0.02, damping=5, stiffness=10, pos=(0, 0, 0.1))
_HIP_X = _Hinge("hip_x", (1, 0, 0), (-25, 5), 0.01, damping=5, stiffness=10)
_HIP_Z = _Hinge("hip_z", (0, 0, 1), (-60, 35), 0.01, damping=5, stiffness=10)
_HIP_Y = _Hinge("hip_y", (0, 1, 0), (-110, 20), 0.008, damping=5, stiffness=20, gear=300)
_KNEE = _Hinge("knee", (0, -1, 0), (-160, -2), 0.006, stiffness=1, pos=(0, 0, 0.02), gear=200)
_SHOULDER1 = _Hinge("shoulder1", (2, 1, 1), (-85, 60), 0.0068, stiffness=1, gear=25)
_SHOULDER2 = _Hinge("shoulder2", (0, -1, 1), (-85, 60), 0.0051, stiffness=1, gear=25)
_ELBOW = _Hinge("elbow", (0, -1, 1), (-90, 50), 0.0028, gear=25)


def _side_joint(joint: _Hinge, side: str) -> _Hinge:
    name = f"{side}_{joint.name}"
    if side == "right":
        return _Hinge(name, joint.axis, joint.range_deg, joint.armature, joint.damping, joint.stiffness,
                      joint.pos, joint.gear)
    return joint.mirrored(name)


def _leg_xml(side: str) -> str:
    s = 1.0 if side == "left" else -1.0
    hx, hz, hy, knee = (_side_joint(j, side) for j in (_HIP_X, _HIP_Z, _HIP_Y, _KNEE))
    return f"""
        <body name="{side}_thigh" pos="{_v(_mirror_point((0, 0.1, -0.04), s))}">
          {hx.xml()}
          {hz.xml()}
          {hy.xml()}
          <geom name="{side}_thigh" type="capsule" fromto="0 0 0 {_v(_mirror_point((0, -0.01, -0.34), s))}"
                size="0.06"/>
          <body name="{side}_shin" pos="{_v(_mirror_point((0, -0.01, -0.403), s))}">
            {knee.xml()}
            <geom name="{side}_shin" type="capsule" fromto="0 0 0 0 0 -0.3" size="0.049"/>
            <body name="{side}_foot" pos="0 0 -0.45">
              <geom name="{side}_foot" type="sphere" pos="0 0 0.1" size="0.075"/>
            </body>
          </body>
        </body>"""


def _arm_xml(side: str) -> str:
    s = 1.0 if side == "left" else -1.0
    sh1, sh2, elbow = (_side_joint(j, side) for j in (_SHOULDER1, _SHOULDER2, _ELBOW))
    m = _mirror_point
    return f"""
      <body name="{side}_upper_arm" pos="{_v(m((0, 0.17, 0.06), s))}">
        {sh1.xml()}
        {sh2.xml()}
        <geom name="{side}_upper_arm" type="capsule" fromto="0 0 0 {_v(m((0.16, 0.16, -0.16), s))}" size="0.04"/>
        <body name="{side}_lower_arm" pos="{_v(m((0.18, 0.18, -0.18), s))}">
          {elbow.xml()}
          <geom name="{side}_lower_arm" type="capsule" size="0.031"
                fromto="{_v(m((0.01, -0.01, 0.01), s))} {_v(m((0.17, -0.17, 0.17), s))}"/>
          <geom name="{side}_hand" type="sphere" pos="{_v(m((0.18, -0.18, 0.18), s))}" size="0.04"/>
        </body>
      </body>"""


SIDES = ("right", "left")
JOINTS = (_ABDOMEN_Z, _ABDOMEN_Y, _ABDOMEN_X,
          *(_side_joint(j, side) for side in SIDES for j in (_HIP_X, _HIP_Z, _HIP_Y, _KNEE)),
          *(_side_joint(j, side) for side in SIDES for j in (_SHOULDER1, _SHOULDER2, _ELBOW)))
"""The 17 hinges in qpos order (the order of the kinematic tree)."""
_ACTUATOR_ORDER = ("abdomen_y", "abdomen_z", "abdomen_x",
                   *(f"{side}_{j}" for side in SIDES for j in ("hip_x", "hip_z", "hip_y", "knee")),
                   *(f"{side}_{j}" for side in SIDES for j in ("shoulder1", "shoulder2", "elbow")))
"""Gymnasium's motor order (so a policy's action vector means the same joint in both)."""
JOINT_NAMES = tuple(j.name for j in JOINTS)
FOOTPRINT_RADIUS = 0.45
"""Metres from the torso's vertical axis to its farthest geom surface, standing at reset (the hands, about
0.42 m; ``tests/test_humanoid.py`` measures it in MuJoCo), rounded up: the composer's clearance."""


class Humanoid(Body):
    """A 17-DoF humanoid (see the module docstring)."""

    footprint_radius = FOOTPRINT_RADIUS

    def __init__(self) -> None:
        self.spec = BodySpec(
            name="humanoid",
            observation=(("z", 1), ("quat", 4), ("joint_pos", 17), ("root_vel", 6), ("joint_vel", 17)),
            action_dim=17, action_low=-CTRL_LIMIT, action_high=CTRL_LIMIT,
            control_period=TIMESTEP * FRAME_SKIP, timestep=TIMESTEP, frame_skip=FRAME_SKIP,
            integrator=INTEGRATOR,
        )

    def model_xml(self, layout: Layout, cell_size: float) -> str:
        world = maze_world_xml(layout, cell_size, floor_contype=0, floor_conaffinity=1)
        gears = {j.name: j.gear for j in JOINTS}
        motors = "\n    ".join(f'<motor name="{n}" joint="{n}" gear="{gears[n]:g}" ctrlrange="-{CTRL_LIMIT} '
                               f'{CTRL_LIMIT}"/>' for n in _ACTUATOR_ORDER)
        sp = self.spec
        return f"""<mujoco model="hide_humanoid">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="{sp.timestep}" integrator="{sp.integrator}" iterations="50" solver="PGS"/>
  {assets_xml(cell_size)}
  <default>
    <joint armature="1" damping="1" limited="true"/>
    <geom contype="1" conaffinity="1" condim="1" margin="0.001" material="body"/>
  </default>
  <worldbody>
    {world}
    <body name="torso" pos="0 0 {TORSO_HEIGHT}">
      <freejoint name="root"/>
      <geom name="torso" type="capsule" fromto="0 -0.07 0 0 0.07 0" size="0.07"/>
      <geom name="head" type="sphere" pos="0 0 0.19" size="0.09"/>
      <geom name="upper_waist" type="capsule" fromto="-0.01 -0.06 -0.12 -0.01 0.06 -0.12" size="0.06"/>
      <body name="lower_waist" pos="-0.01 0 -0.26">
        <geom name="lower_waist" type="capsule" fromto="0 -0.06 0 0 0.06 0" size="0.06"/>
        {_ABDOMEN_Z.xml()}
        {_ABDOMEN_Y.xml()}
        <body name="pelvis" pos="0 0 -0.165">
          {_ABDOMEN_X.xml()}
          <geom name="butt" type="capsule" fromto="-0.02 -0.07 0 -0.02 0.07 0" size="0.09"/>
          {_leg_xml("right")}{_leg_xml("left")}
        </body>
      </body>{_arm_xml("right")}{_arm_xml("left")}
    </body>
  </worldbody>
  <actuator>
    {motors}
  </actuator>
</mujoco>
"""

    def bind(self, model: Any, data: Any) -> Binding:
        qpos, qvel = data.qpos, data.qvel
        pos, vel = qpos[2:24], qvel[0:23]
        concat = np.concatenate
        torso_z = qpos[2:3]

        def observe() -> np.ndarray:
            return concat((pos, vel))

        def extra_info() -> dict[str, Any]:
            return {"flipped": bool(torso_z[0] < FALL_HEIGHT)}

        return Binding(observe=observe, qpos=qpos, qvel=qvel, ctrl=data.ctrl, extra_info=extra_info)

    def reset(self, model: Any, data: Any, rng: np.random.Generator, xy: tuple[float, float]) -> None:
        # gymnasium's Humanoid reset: qpos0 and zero velocity, U(−0.01, 0.01) on every entry; the
        # perturbed quaternion is renormalised so the first observation holds a unit quaternion.
        data.qpos[:] = model.qpos0 + rng.uniform(-RESET_NOISE, RESET_NOISE, size=model.nq)
        quat = data.qpos[3:7]
        quat /= np.linalg.norm(quat)
        data.qpos[0:2] = xy
        data.qvel[:] = rng.uniform(-RESET_NOISE, RESET_NOISE, size=model.nv)
        data.ctrl[:] = 0.0
