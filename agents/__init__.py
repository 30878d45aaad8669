"""agents: bodies, maze layouts and grids, and the gymnasium environments.

Importing the package registers the gymnasium ids (entry-point strings only: MuJoCo and the env
module load when an env is made):

* ``hide/BallMaze-{suite}-{variant}-v0``, ``hide/AntMaze-{suite}-{variant}-v0`` for suite
  ``simple``/``complex`` and variant ``training``/``backward``/``flipped``/``rotated``;
  ``hide/BallMaze-{suite}-v0`` / ``hide/AntMaze-{suite}-v0`` alias the training variant;
  (``hide/HumanoidMaze-…`` likewise);
* ``hide/BallArena-v0``, ``hide/AntArena-v0``, ``hide/HumanoidArena-v0``: an open 10×10-cell room with random
  start and goal;
* ``hide/Reacher3D-v0``: the 3-DoF reacher among random obstacles (``hide.agents.reacher3d``), 300 steps.

Each id is registered with ``max_episode_steps=1000``: gymnasium adds a ``TimeLimit`` (change it with
``gymnasium.make(id, max_episode_steps=N)``) and the env itself sets no limit unless ``max_steps=`` is
given. The envs follow Gymnasium-Robotics' goal-env conventions (``compute_reward``,
``compute_terminated``, ``compute_truncated``, vectorised), so Stable-Baselines3's ``HerReplayBuffer``
works on them.
"""

if __name__ != "hide.agents":  # one name per module: never a second copy under the folder's name
    raise ImportError(f"this is the package 'hide.agents', imported here as {__name__!r} (the folder's name, "
                      "from a checkout on sys.path); import hide.agents instead (docs/architecture.md)")

import os

# Headless rendering by default (the renderers use EGL); MuJoCo reads this once, at its first import,
# so it is set as early as possible. An explicit MUJOCO_GL from the caller wins.
os.environ.setdefault("MUJOCO_GL", "egl")

SUITES = ("simple", "complex")
VARIANTS = ("training", "backward", "flipped", "rotated")
_BODIES = {"ball": "Ball", "ant": "Ant", "humanoid": "Humanoid"}
EPISODE_STEPS = 1000
"""``max_episode_steps`` of the maze and arena ids (``MazeEnv``'s own ``max_steps`` default is the same)."""
REACHER_EPISODE_STEPS = 300
"""``max_episode_steps`` of ``hide/Reacher3D-v0`` (``hide.agents.reacher3d.env.EPISODE_STEPS``)."""


def _register_envs() -> None:
    from gymnasium.envs.registration import register, registry

    def add(env_id: str, entry_point: str, **kwargs: object) -> None:
        if env_id not in registry:  # re-imports (e.g. importlib.reload) must not fail
            register(id=env_id, entry_point=entry_point, kwargs=kwargs, disable_env_checker=True,
                     max_episode_steps=EPISODE_STEPS)

    for body, title in _BODIES.items():
        for suite in SUITES:
            add(f"hide/{title}Maze-{suite}-v0", "hide.agents.maze_env:make_maze_env",
                body=body, suite=suite, variant="training")
            for variant in VARIANTS:
                add(f"hide/{title}Maze-{suite}-{variant}-v0", "hide.agents.maze_env:make_maze_env",
                    body=body, suite=suite, variant=variant)
        add(f"hide/{title}Arena-v0", "hide.agents.maze_env:make_arena_env", body=body)

    if "hide/Reacher3D-v0" not in registry:
        register(id="hide/Reacher3D-v0", entry_point="hide.agents.reacher3d.env:make_reacher_env",
                 disable_env_checker=True, max_episode_steps=REACHER_EPISODE_STEPS)

    from hide.agents.arm import register_arm_envs  # robosuite itself loads only when an arm env is made

    register_arm_envs()


try:
    _register_envs()
except ImportError:  # gymnasium missing: layouts and grids still work, envs are unavailable
    pass
