"""The 3-DoF reacher task: 3-D planning in joint space (the paper's "Representation of Priors and 3D-Planning").

* :mod:`agents.bodies.reacher3` — the arm in MJCF;
* :mod:`agents.reacher3d.cspace` — workspace obstacles → occupied voxels of the joint-space grid (MuJoCo
  collision checks, cached per obstacle set);
* :mod:`agents.reacher3d.tasks` — seeded random obstacle sets and target poses, the bundled task files;
* :mod:`agents.reacher3d.env` — the gymnasium env (``hide/Reacher3D-v0``), the evaluation loop.
"""
