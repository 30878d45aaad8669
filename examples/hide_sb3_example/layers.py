"""The example's layer type: an SB3 SAC actor behind hide's :class:`~hide.byo.PolicyController`.

Everything needed to rebuild the network from a manifest lives here (the code half of the artifact):
the features extractor and :meth:`SACBallController.build_policy`. The weights are the artifact's
safetensors; nothing is pickled.
"""

from __future__ import annotations

from typing import Any

import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from hide.byo import PolicyController, SB3Policy

LAYER_TYPE = "hide_sb3_example.sac_her"


class RelativeGoalExtractor(BaseFeaturesExtractor):
    """``[observation, desired_goal − achieved_goal]``: the policy sees the proprioception and the goal
    relative to the body, never a world position (HiDe's split of state spaces). HER still relabels
    the absolute goals in the replay buffer; only the difference reaches the network."""

    def __init__(self, observation_space: spaces.Dict) -> None:
        obs_dim = int(observation_space["observation"].shape[0])
        goal_dim = int(observation_space["desired_goal"].shape[0])
        super().__init__(observation_space, features_dim=obs_dim + goal_dim)

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        relative = observations["desired_goal"] - observations["achieved_goal"]
        return torch.cat([observations["observation"], relative], dim=-1)


class SACBallController(PolicyController):
    """An SB3 SAC actor (``options``: ``algorithm``, ``obs_dim``, ``action_dim``, ``net_arch``) as a controller."""

    LAYER_TYPE = LAYER_TYPE

    @classmethod
    def build_policy(cls, options: dict[str, Any]) -> nn.Module:
        return SB3Policy.build(str(options.get("algorithm", "SAC")), int(options["obs_dim"]),
                               int(options["action_dim"]), net_arch=list(options["net_arch"]),
                               features_extractor_class=RelativeGoalExtractor)
