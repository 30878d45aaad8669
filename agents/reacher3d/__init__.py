"""The 3-DoF reacher task: 3-D planning in joint space (the paper's "Representation of Priors and 3D-Planning").

* :mod:`hide.agents.bodies.reacher3` — the arm in MJCF;
* :mod:`hide.agents.reacher3d.cspace` — workspace obstacles → occupied voxels of the joint-space grid (MuJoCo
  collision checks, cached per obstacle set);
* :mod:`hide.agents.reacher3d.tasks` — seeded random obstacle sets and target poses, the bundled task files;
* :mod:`hide.agents.reacher3d.env` — the gymnasium env (``hide/Reacher3D-v0``), the evaluation loop.
"""
