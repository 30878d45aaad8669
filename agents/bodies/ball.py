"""The ball: a point mass on the floor pushed by two planar motors (the paper's "DMPoint").

Sphere r = 0.5 m, mass 0.3 kg, centre at z = 0.5; slide joints ``root_x``/``root_y`` (damping 0.1) and
an unlimited hinge ``rot`` about z (damping 0.1). Two motors act on fixed tendons (one per slide
joint), gear 10, ``ctrlrange [−1, 1]``: up to 10 N per axis. Timestep 0.02 s (Euler; MuJoCo's Euler
integrates joint damping implicitly), ``frame_skip`` 5 → 0.1 s per action, as in the reference.

The ball has no z joint, so floor contact would only add friction at a touching distance of 0: the
floor is visual only for the ball (``contype=conaffinity=0``) and the walls are its only contacts.
Proprioception: ``(rot, vx, vy, ω)``; the world xy (``qpos[0:2]``) goes to the planner only.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from hide.agents.bodies.base import Binding, Body, BodySpec, assets_xml, maze_world_xml
from hide.agents.maze import Layout

TIMESTEP = 0.02
FRAME_SKIP = 5
RADIUS = 0.5


class Ball(Body):
    """Point-mass ball (see the module docstring for the model)."""

    footprint_radius = RADIUS

    spec = BodySpec(
        name="ball",
        observation=(("rot", 1), ("vx", 1), ("vy", 1), ("omega", 1)),
        action_dim=2, action_low=-1.0, action_high=1.0,
        control_period=TIMESTEP * FRAME_SKIP, timestep=TIMESTEP, frame_skip=FRAME_SKIP,
        integrator="Euler",
    )

    def model_xml(self, layout: Layout, cell_size: float) -> str:
        world = maze_world_xml(layout, cell_size, floor_contype=0, floor_conaffinity=0)
        return f"""<mujoco model="hide_ball">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{TIMESTEP}" integrator="Euler"/>
  {assets_xml(cell_size)}
  <worldbody>
    {world}
    <body name="ball" pos="0 0 0.5">
      <joint name="root_x" type="slide" axis="1 0 0" damping="0.1"/>
      <joint name="root_y" type="slide" axis="0 1 0" damping="0.1"/>
      <joint name="rot" type="hinge" axis="0 0 1" damping="0.1"/>
      <geom name="ball" type="sphere" size="{RADIUS}" mass="0.3" material="body" contype="1" conaffinity="0"
            condim="3" friction="1 0.005 0.0001"/>
      <site name="heading" type="box" pos="0.3 0 0.45" size="0.2 0.05 0.05" rgba="0.2 0.2 0.2 1"/>
    </body>
  </worldbody>
  <tendon>
    <fixed name="t1"><joint joint="root_x" coef="1"/></fixed>
    <fixed name="t2"><joint joint="root_y" coef="1"/></fixed>
  </tendon>
  <actuator>
    <motor name="push_x" tendon="t1" gear="10" ctrlrange="-1 1"/>
    <motor name="push_y" tendon="t2" gear="10" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
"""

    def bind(self, model: Any, data: Any) -> Binding:
        qpos, qvel = data.qpos, data.qvel
        rot, vel = qpos[2:3], qvel[0:3]
        concat = np.concatenate

        def observe() -> np.ndarray:
            return concat((rot, vel))

        return Binding(observe=observe, qpos=qpos, qvel=qvel, ctrl=data.ctrl)

    def reset(self, model: Any, data: Any, rng: np.random.Generator, xy: tuple[float, float]) -> None:
        # Reference (§5.4): the three joint positions get U(−0.1, 0.1) noise, then xy is overwritten
        # by the start cell centre, so only the heading stays noisy; velocities start at zero.
        data.qpos[:] = model.qpos0 + rng.uniform(-0.1, 0.1, size=model.nq)
        data.qpos[0:2] = xy
        data.qvel[:] = 0.0
        data.ctrl[:] = 0.0
