"""controllers: the goal-conditioned control layer (DDPG actor = the published policy) and its learner."""

from controllers.ddpg import Controller, ControllerConfig, Critic, DDPGConfig, DDPGLearner, q_offset
from controllers.replay import ReplayBuffer

__all__ = [
    "Controller", "ControllerConfig", "Critic", "DDPGConfig", "DDPGLearner", "ReplayBuffer", "q_offset",
]
