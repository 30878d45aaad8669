"""controllers: the goal-conditioned control layer (DDPG actor = the published policy) and its learner."""

if __name__ != "hide.controllers":  # one name per module: never a second copy under the folder's name
    raise ImportError(f"this is the package 'hide.controllers', imported here as {__name__!r} (the folder's name, "
                      "from a checkout on sys.path); import hide.controllers instead (docs/architecture.md)")

from hide.controllers.ddpg import Controller, ControllerConfig, Critic, DDPGConfig, DDPGLearner, q_offset
from hide.controllers.replay import ReplayBuffer

__all__ = [
    "Controller", "ControllerConfig", "Critic", "DDPGConfig", "DDPGLearner", "ReplayBuffer", "q_offset",
]
