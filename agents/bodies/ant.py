"""The ant: the gym-style 8-joint quadruped with the reference's weak motors (gear 16).

Torso sphere r = 0.25 m on a free joint at z = 0.75; four legs along the diagonals, each an
auxiliary segment, a thigh (hinge ``hip_k`` about z, ±30°) and a shin (hinge ``ankle_k``, 30..70° on
legs 1 and 4, −70..−30° on legs 2 and 3 — the sign conventions of gym's ant, positive or negative
always meaning "foot down"). Capsules r = 0.08, density 5, friction (1, 0.5, 0.5); joints armature 1,
damping 1. Eight motors, ``ctrlrange [−1, 1]``, gear 16, in gym's actuator order
(hip_4, ankle_4, hip_1, ankle_1, hip_2, ankle_2, hip_3, ankle_3).

Integration: as the reference, RK4 at 0.02 s with 10 substeps (0.2 s per action; H = 40 actions = 8 s
per subgoal). Cheaper schemes at the same step size walk the same under random actions but not under a
trained gait: with semi-implicit Euler at 0.02 s (this body's scheme until 2026-12-14) the same trained
controllers flip over 5-16x as often in the open arena (published controller: 3.6 vs 0.3 flips per 100
subgoals), and flips were the ant's main failure in the mazes. Euler needs a ~0.007 s step to match
RK4, which saves only ~30 % of RK4's time. ``scripts/controller_probe.py --scheme`` measures this (README, ant);
``bench/bench_env.py --ant-integrators`` compares the schemes under random actions.

Proprioception (27): ``z, quat(w, x, y, z), 8 joint angles, 6 free-joint velocities, 8 joint
velocities`` — ``qpos[2:15]`` and ``qvel[0:14]``; the world xy ``qpos[0:2]`` goes to the planner only.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from hide.agents.bodies.base import Binding, Body, BodySpec, Symmetry, assets_xml, maze_world_xml
from hide.agents.maze import Layout

TIMESTEP = 0.02
FRAME_SKIP = 10
INTEGRATOR = "RK4"

# (leg index, in-plane direction, ankle axis, ankle range in degrees); gym's naming and signs.
_LEGS = (
    (1, (1.0, 1.0), (-1.0, 1.0), (30.0, 70.0)),
    (2, (-1.0, 1.0), (1.0, 1.0), (-70.0, -30.0)),
    (3, (-1.0, -1.0), (-1.0, 1.0), (-70.0, -30.0)),
    (4, (1.0, -1.0), (1.0, 1.0), (30.0, 70.0)),
)
_ACTUATOR_ORDER = (4, 1, 2, 3)
_SEGMENTS = (0.2, 0.2, 0.4)
"""Per-axis extent (m) of each leg's auxiliary segment, thigh and shin, along its diagonal."""
_CAPSULE_RADIUS = 0.08
FOOTPRINT_RADIUS = (_SEGMENTS[0] + _SEGMENTS[1] + _SEGMENTS[2] * math.cos(math.radians(30.0))) * math.sqrt(2.0) \
    + _CAPSULE_RADIUS
"""1.136 m: a foot's reach from the torso centre, legs on the diagonals with the shins at their flattest
(30°, the ankle limit a standing ant rests on); ``tests/test_composer.py`` checks it in MuJoCo."""
JOINT_NAMES = tuple(f"{kind}_{k}" for k, *_ in _LEGS for kind in ("hip", "ankle"))
"""Hinge joints in qpos order."""


def _leg_xml(index: int, d: tuple[float, float], axis: tuple[float, float],
             ankle_range: tuple[float, float]) -> str:
    dx, dy = d
    a, t, s = _SEGMENTS
    return f"""
      <body name="leg{index}" pos="0 0 0">
        <geom name="aux{index}" type="capsule" fromto="0 0 0 {a * dx} {a * dy} 0"/>
        <body name="thigh{index}" pos="{a * dx} {a * dy} 0">
          <joint name="hip_{index}" type="hinge" axis="0 0 1" range="-30 30"/>
          <geom name="thigh{index}" type="capsule" fromto="0 0 0 {t * dx} {t * dy} 0"/>
          <body name="shin{index}" pos="{t * dx} {t * dy} 0">
            <joint name="ankle_{index}" type="hinge" axis="{axis[0]} {axis[1]} 0"
                   range="{ankle_range[0]} {ankle_range[1]}"/>
            <geom name="shin{index}" type="capsule" fromto="0 0 0 {s * dx} {s * dy} 0"/>
          </body>
        </body>
      </body>"""


def _joint_map(sources: dict[int, tuple[int, float, float]]) -> np.ndarray:
    """8×8 matrix over the hinge joints (``JOINT_NAMES`` order): leg ``k`` of the new state takes the
    hip and ankle angles of leg ``j``, times their signs, for ``sources[k] = (j, hip sign, ankle sign)``."""
    m = np.zeros((8, 8))
    for k, (j, hip_sign, ankle_sign) in sources.items():
        m[2 * (k - 1), 2 * (j - 1)] = hip_sign
        m[2 * (k - 1) + 1, 2 * (j - 1) + 1] = ankle_sign
    return m


def _ant_generators() -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The ant's two symmetry generators as ``(obs, action, xy)`` matrices.

    ``rot90``: the world turned 90° counter-clockwise about z, legs relabelled ``k → k+1`` so the torso
    keeps its orientation (``R' = Rz R Rzᵀ``): the quaternion's vector part, the world linear velocity,
    the torso-frame angular velocity and planar vectors all turn by Rz; a hip angle moves to the next
    leg as it is, an ankle angle with the sign of the two legs' ankle axes (``−`` from an odd leg to an
    even one: their "foot down" directions are opposite). ``mirror``: ``y → −y``, legs ``1↔4, 2↔3``;
    polar vectors flip y, axial ones (the quaternion's vector part, the angular velocity) flip x and z,
    hip angles change sign (their axis is z), ankle angles keep theirs."""
    turn = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    flip_polar, flip_axial = np.diag([1.0, -1.0, 1.0]), np.diag([-1.0, 1.0, -1.0])
    joints = {"rot90": _joint_map({2: (1, 1.0, -1.0), 3: (2, 1.0, 1.0), 4: (3, 1.0, -1.0), 1: (4, 1.0, 1.0)}),
              "mirror": _joint_map({1: (4, -1.0, 1.0), 4: (1, -1.0, 1.0), 2: (3, -1.0, 1.0), 3: (2, -1.0, 1.0)})}
    vectors = {"rot90": (turn, turn), "mirror": (flip_polar, flip_axial)}
    act = [JOINT_NAMES.index(f"{kind}_{k}") for k in _ACTUATOR_ORDER for kind in ("hip", "ankle")]
    out = {}
    for name, joint in joints.items():
        polar, axial = vectors[name]
        obs = np.zeros((27, 27))
        obs[0, 0] = 1.0                                          # torso height
        obs[1, 1] = 1.0                                          # quaternion w
        obs[2:5, 2:5] = axial                                    # quaternion x, y, z
        obs[5:13, 5:13] = joint                                  # joint angles
        obs[13:16, 13:16] = polar                                # world linear velocity
        obs[16:19, 16:19] = axial                                # torso-frame angular velocity
        obs[19:27, 19:27] = joint                                # joint velocities
        out[name] = (obs, joint[np.ix_(act, act)], polar[:2, :2])
    return out


class Ant(Body):
    """Gym-style ant (see the module docstring); ``timestep``/``frame_skip``/``integrator`` are
    parameters only so the benchmark can compare integration schemes — environments use the defaults."""

    footprint_radius = FOOTPRINT_RADIUS

    def __init__(self, timestep: float = TIMESTEP, frame_skip: int = FRAME_SKIP,
                 integrator: str = INTEGRATOR) -> None:
        if integrator not in ("Euler", "RK4", "implicit", "implicitfast"):
            raise ValueError(f"unknown MuJoCo integrator {integrator!r} "
                             "(expected Euler, RK4, implicit or implicitfast)")
        if timestep <= 0 or frame_skip < 1:
            raise ValueError(f"need timestep > 0 and frame_skip >= 1, got {timestep}, {frame_skip}")
        self.spec = BodySpec(
            name="ant",
            observation=(("z", 1), ("quat", 4), ("joint_pos", 8), ("root_vel", 6), ("joint_vel", 8)),
            action_dim=8, action_low=-1.0, action_high=1.0,
            control_period=timestep * frame_skip, timestep=timestep, frame_skip=frame_skip,
            integrator=integrator,
        )

    def model_xml(self, layout: Layout, cell_size: float) -> str:
        world = maze_world_xml(layout, cell_size, floor_contype=0, floor_conaffinity=1)
        legs = "".join(_leg_xml(*leg) for leg in _LEGS)
        motors = "\n    ".join(
            f'<motor name="{kind}_{k}" joint="{kind}_{k}" gear="16" ctrlrange="-1 1"/>'
            for k in _ACTUATOR_ORDER for kind in ("hip", "ankle"))
        sp = self.spec
        return f"""<mujoco model="hide_ant">
  <compiler angle="degree" autolimits="true"/>
  <option timestep="{sp.timestep}" integrator="{sp.integrator}"/>
  {assets_xml(cell_size)}
  <default>
    <joint armature="1" damping="1"/>
    <geom density="5" friction="1 0.5 0.5" size="{_CAPSULE_RADIUS}" contype="1" conaffinity="0" condim="3"
          material="body"/>
  </default>
  <worldbody>
    {world}
    <body name="torso" pos="0 0 0.75">
      <freejoint name="root"/>
      <geom name="torso" type="sphere" size="0.25"/>{legs}
    </body>
  </worldbody>
  <actuator>
    {motors}
  </actuator>
</mujoco>
"""

    def bind(self, model: Any, data: Any) -> Binding:
        qpos, qvel = data.qpos, data.qvel
        pos, vel = qpos[2:15], qvel[0:14]
        concat = np.concatenate
        torso = model.body("torso").id
        up_z = data.xmat[torso, 8:9]  # z component of the torso's z axis (row-major R[2, 2])

        def observe() -> np.ndarray:
            return concat((pos, vel))

        def extra_info() -> dict[str, Any]:
            # Flipped = the torso's "up" axis points below the horizon. Reported, never terminal
            # (as in the paper, where flips are the ant's main failure).
            return {"flipped": bool(up_z[0] < 0.0)}

        return Binding(observe=observe, qpos=qpos, qvel=qvel, ctrl=data.ctrl, extra_info=extra_info)

    def symmetries(self) -> tuple[Symmetry, ...]:
        """The 8 symmetries of the square (rotations by 90° and reflections): the legs sit on the
        diagonals and the floor's friction pyramids are axis-aligned, so the physics is invariant
        under exactly this group (see :func:`_ant_generators`)."""
        return Symmetry.group(_ant_generators())

    def reset(self, model: Any, data: Any, rng: np.random.Generator, xy: tuple[float, float]) -> None:
        # Reference (§5.3): qpos0 + U(−0.1, 0.1) on every entry, qvel ~ N(0, 0.1²), xy then set to
        # the start. We renormalise the perturbed quaternion (MuJoCo would at the first step) so the
        # first observation already holds a unit quaternion.
        data.qpos[:] = model.qpos0 + rng.uniform(-0.1, 0.1, size=model.nq)
        quat = data.qpos[3:7]
        quat /= np.linalg.norm(quat)
        data.qpos[0:2] = xy
        data.qvel[:] = rng.normal(0.0, 0.1, size=model.nv)
        data.ctrl[:] = 0.0
