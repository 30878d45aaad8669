"""Goal-conditioned DDPG control layer (HiDe's lowest level) — the public names, from their modules.

Configs: :mod:`hide.controllers.configs`; networks (the published :class:`Controller`, the critic):
:mod:`hide.controllers.networks`; the learner and its checkpoints: :mod:`hide.controllers.learner`.

* :class:`Controller` is the published policy: an actor MLP ``[proprio obs, relative goal] → action``
  (ReLU hidden layers, ``tanh`` output scaled to the action bounds), optionally with a running input
  normaliser that is part of its ``state_dict``.
* :class:`DDPGLearner` owns what only training needs: the critic with a bounded Q,
  ``Q = −H·sigmoid(z + q_offset)`` with ``q_offset = −ln(H/q_init − 1)`` (so the untrained critic is
  optimistic, ``Q ≈ −q_init``, and every value lies in ``(−H, 0)``), target networks moved by Polyak
  averaging, Adam optimisers, exploration noise and flat safetensors checkpoints.

Learning (per update, one batch): ``y = clip(r + γ(1−done)·Q'(s', g', π'(s', g')), −H, 0)``; critic MSE
to ``y``; actor maximises ``Q(s, g, π(s, g))`` under the just-updated critic; targets ``θ' ← θ' + τ(θ − θ')``.

Speed matters (the learner bounds training speed): the update uses fused Adam, ``set_to_none`` grads,
an actor backward restricted to the actor's parameters (no critic weight gradients are formed for the
actor loss), in-place ReLU/clamp and one ``torch._foreach_lerp_`` over all target tensors. ``act`` at
batch 1 runs in numpy on views of the parameters (no autograd or dispatcher overhead per env step).
"""

from __future__ import annotations

from hide.controllers.configs import ControllerConfig, DDPGConfig, q_offset
from hide.controllers.learner import DDPGLearner
from hide.controllers.networks import MLP, Controller, Critic

__all__ = ["ControllerConfig", "Controller", "Critic", "DDPGConfig", "DDPGLearner", "MLP", "q_offset"]
