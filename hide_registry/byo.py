"""Bring your own layers: wrap your own controller or planner so it publishes, composes, evaluates and
serves like the built-in ones (guide: ``docs/bring-your-own.md``).

A layer in a registry is code + data: the *code* is a class in a package you install (declared in the
``hide.layers`` entry-point group, :mod:`hide.layers`), the *data* is its JSON config and its
float32 weights in safetensors. Nothing is pickled, so the class must be able to rebuild your network from
the config alone. This module gives the base classes that do the rest:

* :class:`PolicyController` — any ``torch.nn.Module`` policy ``(obs, goal) → action`` as a controller.
  Subclass it, set ``LAYER_TYPE`` and implement :meth:`PolicyController.build_policy` (JSON options →
  an untrained module of the right shape). :class:`SB3Policy` adapts a Stable-Baselines3 SAC/TD3/DDPG
  actor to that call (``hide[sb3]``).
* :class:`GridPlanner` — your own planner on the occupancy grid: implement
  :meth:`GridPlanner.choose` (grid, frame, position, goal → absolute subgoal).
* :func:`controller_interface` / :func:`planner_interface` — the :class:`InterfaceSpec` that the
  composer checks (state the truth: how the layer was trained).
* :func:`publish_layer` — export + publish into a :class:`~hide.registry.Registry`.

Then ``hide compose --planner ball --controller NAME``, ``hide eval`` and ``hide serve`` work as for any
layer, in every process where your package is installed.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from hide.agents.grid import GridFrame, check_plan_call
from hide.artifact import ArtifactError
from hide.interface import (
    ActionSpec,
    GridSpec,
    InterfaceSpec,
    ObservationField,
    SubgoalSpec,
    TensorSpec,
)

Bounds = tuple[tuple[float, float], ...]


# --------------------------------------------------------------------------------------------------
# interface specs
# --------------------------------------------------------------------------------------------------
def controller_interface(body: str, *, subgoal_bounds: Bounds = ((-10.0, 10.0), (-10.0, 10.0)),
                         threshold: float = 0.5, horizon: int = 40, cell_size: float | None = 4.0,
                         observation: Sequence[tuple[str, int]] | None = None, action_dim: int | None = None,
                         action_low: float | None = None, action_high: float | None = None,
                         control_period: float | None = None, extra: dict[str, Any] | None = None) -> InterfaceSpec:
    """The interface of a controller for ``body`` (a body of ``hide.agents.bodies``: observation, action and control
    period are read from the body; another name needs them given).

    ``subgoal_bounds`` is the range of relative subgoals (metres) the controller was *trained* on,
    ``threshold`` the reach test it was trained with (``|subgoal − xy|∞``), ``horizon`` H its primitive
    steps per subgoal, ``cell_size`` the maze cell size of its training task (``None``: not grid-bound).
    """
    from hide.agents.bodies import BODY_NAMES

    if body in BODY_NAMES:
        from hide.agents.bodies import get_body

        spec = get_body(body).spec
        observation = tuple(spec.observation) if observation is None else observation
        action_dim = spec.action_dim if action_dim is None else action_dim
        action_low = spec.action_low if action_low is None else action_low
        action_high = spec.action_high if action_high is None else action_high
        control_period = spec.control_period if control_period is None else control_period
    if observation is None or action_dim is None:
        raise ValueError(f"body {body!r} is not built in: give observation=[(name, size), ...] and action_dim")
    fields = tuple(ObservationField(str(n), int(s)) for n, s in observation)
    obs_dim = sum(f.size for f in fields)
    extra = dict(extra or {})
    if cell_size is not None:
        extra.setdefault("cell_size", float(cell_size))
    return InterfaceSpec(
        kind="controller", body=body,
        subgoal=SubgoalSpec(bounds=tuple((float(a), float(b)) for a, b in subgoal_bounds),
                            threshold=float(threshold)),
        inputs=(TensorSpec("observation", (obs_dim,), "float32", "proprioception"),
                TensorSpec("goal", (2,), "float32", "subgoal relative to the body, metres")),
        outputs=(TensorSpec("action", (int(action_dim),), "float32"),),
        observation=fields,
        action=ActionSpec(int(action_dim), -1.0 if action_low is None else float(action_low),
                          1.0 if action_high is None else float(action_high)),
        control_period=control_period, horizon=int(horizon), extra=extra)


def planner_interface(*, body: str = "ball", cell_size: float = 4.0, pixels_per_cell: int = 4,
                      subgoal_bounds: Bounds = ((-10.0, 10.0), (-10.0, 10.0)), threshold: float = 0.5,
                      horizon: int = 40, extra: dict[str, Any] | None = None) -> InterfaceSpec:
    """The interface of a planner that reads the occupancy grid at ``pixels_per_cell`` pixels per
    ``cell_size``-metre cell and emits subgoals within ``subgoal_bounds`` of the body (metres)."""
    return InterfaceSpec(
        kind="planner", body=body,
        subgoal=SubgoalSpec(bounds=tuple((float(a), float(b)) for a, b in subgoal_bounds),
                            threshold=float(threshold)),
        inputs=(TensorSpec("occupancy", (-1, -1), "float32", "1 free, 0 wall, row 0 north"),
                TensorSpec("position", (2,), "float32"), TensorSpec("goal", (2,), "float32")),
        outputs=(TensorSpec("subgoal", (2,), "float32", "relative to the position, metres"),),
        grid=GridSpec(cell_size=float(cell_size), pixels_per_cell=int(pixels_per_cell)),
        horizon=int(horizon), extra=dict(extra or {}))


# --------------------------------------------------------------------------------------------------
# the config every wrapped layer carries
# --------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ForeignLayerConfig:
    """What rebuilds a wrapped layer: its interface (``InterfaceSpec.to_dict()``) and the JSON ``options``
    that the layer class's ``build_policy``/``build_module`` turns into an untrained network."""

    interface: dict[str, Any]
    options: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.interface, dict) or not isinstance(self.options, dict):
            raise ValueError("ForeignLayerConfig needs an interface dict and an options dict")
        InterfaceSpec.from_dict(self.interface)  # ValueError naming the bad field
        try:
            json.dumps(self.options, allow_nan=False)
        except (TypeError, ValueError) as exc:
            raise ValueError(f"options must be plain JSON (numbers, strings, lists, dicts): {exc}") from exc

    def to_dict(self) -> dict[str, Any]:
        return {"interface": json.loads(json.dumps(self.interface)), "options": json.loads(json.dumps(self.options))}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ForeignLayerConfig:
        if not isinstance(data, dict) or "interface" not in data:
            got = sorted(data) if isinstance(data, dict) else data
            raise ValueError(f"config needs an 'interface' object, got {got!r}")
        unknown = set(data) - {"interface", "options"}
        if unknown:
            raise ValueError(f"unknown config fields {sorted(unknown)}")
        return cls(interface=data["interface"], options=data.get("options", {}))


def _check_float32(module: nn.Module, what: str) -> None:
    bad = [k for k, v in module.state_dict().items() if v.dtype != torch.float32]
    if bad:
        raise ArtifactError(f"{what}: every tensor must be float32 (the layer convention); not: {', '.join(bad)}")


# --------------------------------------------------------------------------------------------------
# controllers
# --------------------------------------------------------------------------------------------------
def _foreign_spec(layer: nn.Module, config: Any, kind: str) -> InterfaceSpec:
    """The checked interface of a wrapped foreign layer: the class sets ``LAYER_TYPE``, the config is a
    :class:`ForeignLayerConfig`, and its interface is a ``kind`` one (a controller with an action spec, a
    planner with a grid spec)."""
    name = type(layer).__name__
    if not layer.LAYER_TYPE:
        raise TypeError(f"{name} must set the class attribute LAYER_TYPE")
    if not isinstance(config, ForeignLayerConfig):
        raise TypeError(f"{name} needs a ForeignLayerConfig, got {type(config).__name__}")
    spec = InterfaceSpec.from_dict(config.interface)
    if kind == "controller" and (spec.kind != "controller" or spec.action is None):
        raise ValueError("a controller's interface needs kind 'controller' and an action spec")
    if kind == "planner" and (spec.kind != "planner" or spec.grid is None):
        raise ValueError("a planner's interface needs kind 'planner' and a grid spec")
    return spec


class PolicyController(nn.Module):
    """Any ``torch.nn.Module`` policy as a HiDe controller.

    Subclass, set ``LAYER_TYPE`` (also the name of your ``hide.layers`` entry point) and implement
    :meth:`build_policy`. The policy is called as ``policy(obs (B, obs_dim), goal (B, 2)) -> (B, action_dim)``
    with the proprioception and the subgoal *relative to the body* — never world positions. Override
    :meth:`policy_action` for another calling convention. Actions are clipped to the interface's bounds.

    Args:
        config: the interface and the options :meth:`build_policy` reads.
        policy: a trained policy to wrap (its parameters must fit ``build_policy(options)``'s exactly);
            ``None`` builds an untrained one (how a registry rebuilds the layer before loading weights).
    """

    LAYER_TYPE: ClassVar[str] = ""
    CONFIG_CLASS: ClassVar[type] = ForeignLayerConfig

    def __init__(self, config: ForeignLayerConfig, policy: nn.Module | None = None) -> None:
        super().__init__()
        self.config, self._spec = config, _foreign_spec(self, config, "controller")
        self.policy = self.build_policy(dict(config.options)) if policy is None else policy
        if not isinstance(self.policy, nn.Module):
            raise TypeError(f"build_policy must return an nn.Module, got {type(self.policy).__name__}")
        _check_float32(self.policy, type(self).__name__)
        self.eval()

    @classmethod
    def build_policy(cls, options: dict[str, Any]) -> nn.Module:
        """An untrained policy of the architecture ``options`` describe (override this)."""
        raise NotImplementedError(f"{cls.__name__}.build_policy(options) must build the policy network")

    def policy_action(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """The policy's raw action for a batch (override for another calling convention)."""
        return self.policy(obs, goal)

    def interface(self) -> InterfaceSpec:
        """The published interface (from the config)."""
        return self._spec

    def forward(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        """Batched greedy actions, clipped to the action bounds."""
        a = self.policy_action(obs, goal)
        return a.clamp(self._spec.action.low, self._spec.action.high)

    def act(self, obs: Any, goal: Any) -> np.ndarray:
        """Greedy action(s), numpy in and out: ``obs (obs_dim,)`` + ``goal (2,)`` → ``(action_dim,)``, or
        batched ``(B, ·)`` → ``(B, action_dim)`` (the call :class:`~hide.hierarchy.HierarchicalAgent`
        makes)."""
        spec = self._spec
        o = np.asarray(obs, dtype=np.float32)
        g = np.asarray(goal, dtype=np.float32)
        single = g.ndim == 1
        g2 = g.reshape(-1, len(spec.subgoal.dims))
        o2 = o.reshape(-1, spec.observation_dim) if spec.observation_dim else np.zeros((len(g2), 0), np.float32)
        if o2.shape[0] != g2.shape[0]:
            raise ValueError(f"{type(self).__name__}.act: {o2.shape[0]} observations but {g2.shape[0]} goals")
        with torch.inference_mode():
            a = self(torch.from_numpy(o2), torch.from_numpy(g2)).cpu().numpy().astype(np.float32)
        if a.shape != (g2.shape[0], spec.action.dim):
            raise ValueError(f"{type(self).__name__}: the policy returned shape {a.shape}, expected "
                             f"({g2.shape[0]}, {spec.action.dim})")
        return a[0] if single else a


class SB3Policy(nn.Module):
    """A Stable-Baselines3 SAC / TD3 / DDPG actor called as ``(obs, goal_relative) → action``.

    The actor is fed the dict observation of a goal env, ``{"observation": obs, "achieved_goal": 0,
    "desired_goal": goal_relative}``: correct exactly when its features extractor reads the goal only
    through ``desired_goal − achieved_goal`` (as the ``examples/`` package's extractor does — a controller
    must not see world positions). Actions come back in the action space's units.
    """

    def __init__(self, actor: nn.Module, action_low: float = -1.0, action_high: float = 1.0) -> None:
        super().__init__()
        self.actor = actor
        self.low, self.high = float(action_low), float(action_high)
        self._deterministic = "deterministic" in _forward_parameters(actor)

    @staticmethod
    def build(algorithm: str, obs_dim: int, action_dim: int, *, goal_dim: int = 2, action_low: float = -1.0,
              action_high: float = 1.0, **policy_kwargs: Any) -> SB3Policy:
        """An untrained actor of ``algorithm`` (``"SAC"``, ``"TD3"``, ``"DDPG"``) for a goal env with an
        ``obs_dim`` observation and ``goal_dim`` goals; ``policy_kwargs`` as SB3's (``net_arch``,
        ``features_extractor_class`` …)."""
        from gymnasium import spaces

        policies = _sb3_policies()
        if algorithm not in policies:
            raise ValueError(f"unsupported SB3 algorithm {algorithm!r}; expected one of {', '.join(policies)}")
        box = lambda n: spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)  # noqa: E731
        obs_space = spaces.Dict({"observation": box(obs_dim), "achieved_goal": box(goal_dim),
                                 "desired_goal": box(goal_dim)})
        act_space = spaces.Box(action_low, action_high, shape=(action_dim,), dtype=np.float32)
        policy = policies[algorithm](obs_space, act_space, lambda _: 0.0, **policy_kwargs)
        return SB3Policy(policy.actor, action_low, action_high)

    @classmethod
    def from_model(cls, model: Any) -> SB3Policy:
        """A copy of a trained SB3 model's actor (``model.policy.actor``), on the CPU."""
        import copy

        actor = copy.deepcopy(model.policy.actor).cpu()
        space = model.action_space
        return cls(actor, float(np.min(space.low)), float(np.max(space.high)))

    def forward(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        batch = {"observation": obs, "achieved_goal": torch.zeros_like(goal), "desired_goal": goal}
        squashed = self.actor(batch, deterministic=True) if self._deterministic else self.actor(batch)
        return self.low + (squashed + 1.0) * 0.5 * (self.high - self.low)  # SB3's unscale_action


def _forward_parameters(module: nn.Module) -> list[str]:
    import inspect

    return list(inspect.signature(module.forward).parameters)


def _sb3_policies() -> dict[str, Any]:
    try:
        from stable_baselines3.ddpg.policies import MultiInputPolicy as DDPGPolicy
        from stable_baselines3.sac.policies import MultiInputPolicy as SACPolicy
        from stable_baselines3.td3.policies import MultiInputPolicy as TD3Policy
    except ImportError as exc:
        raise ImportError("SB3Policy needs Stable-Baselines3: pip install 'hide[sb3]'") from exc
    return {"SAC": SACPolicy, "TD3": TD3Policy, "DDPG": DDPGPolicy}


# --------------------------------------------------------------------------------------------------
# planners
# --------------------------------------------------------------------------------------------------
@dataclass
class GridPlan:
    """A planner decision as :class:`~hide.hierarchy.HierarchicalAgent` reads it."""

    subgoal: np.ndarray
    """(2,) relative to the position, metres."""
    frame: str
    relative: np.ndarray
    absolute: np.ndarray
    """(2,) world xy, metres."""
    pixel: tuple[int, int]
    covariance: np.ndarray | None = None
    value_map: np.ndarray | None = None


class GridPlanner(nn.Module):
    """Your own planner on HiDe's occupancy grid (1 free, 0 wall, row 0 north; ``hide.agents.grid.GridFrame``
    converts world ↔ pixels).

    Subclass, set ``LAYER_TYPE`` and implement :meth:`choose`; override :meth:`build_module` if the
    planner has weights (they are saved as ``module.*``). :meth:`plan` validates the call and wraps the
    answer.
    """

    LAYER_TYPE: ClassVar[str] = ""
    CONFIG_CLASS: ClassVar[type] = ForeignLayerConfig

    def __init__(self, config: ForeignLayerConfig, module: nn.Module | None = None) -> None:
        super().__init__()
        self.config, self._spec = config, _foreign_spec(self, config, "planner")
        self.module = self.build_module(dict(config.options)) if module is None else module
        _check_float32(self.module, type(self).__name__)
        self.eval()

    @classmethod
    def build_module(cls, options: dict[str, Any]) -> nn.Module:
        """The planner's (untrained) network; the default has no weights."""
        return nn.Module()

    def choose(self, occupancy: np.ndarray, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """The next subgoal as absolute world xy (metres); override this."""
        raise NotImplementedError(f"{type(self).__name__}.choose(occupancy, frame, pos_xy, goal_xy) must pick "
                                  "a subgoal")

    def interface(self) -> InterfaceSpec:
        return self._spec

    def plan(self, occupancy: np.ndarray, frame: GridFrame, pos_xy: np.ndarray, goal_xy: np.ndarray) -> GridPlan:
        """One decision (the call :class:`~hide.hierarchy.HierarchicalAgent` makes)."""
        occ, pos, goal = check_plan_call(occupancy, frame, pos_xy, goal_xy, self._spec.grid.metres_per_pixel,
                                         inside=False)
        with torch.inference_mode():
            absolute = np.asarray(self.choose(occ, frame, pos, goal), dtype=np.float64).reshape(-1)
        if absolute.shape != (2,) or not np.isfinite(absolute).all():
            raise ValueError(f"{type(self).__name__}.choose returned {absolute!r}, not a finite world xy")
        row, col = (int(v) for v in frame.pixel_index(absolute))
        relative = absolute - pos
        return GridPlan(subgoal=relative, frame="relative", relative=relative, absolute=absolute, pixel=(row, col))


# --------------------------------------------------------------------------------------------------
# publishing
# --------------------------------------------------------------------------------------------------
def publish_layer(registry: Any, layer: nn.Module, name: str, *, training: dict[str, Any] | None = None,
                  results: dict[str, Any] | None = None) -> Any:
    """Export ``layer`` (weights → safetensors, config + interface + plugin package → manifest) and publish
    it as ``<kind>/<name>`` in ``registry`` (a :class:`~hide.registry.Registry` or its root path);
    returns the :class:`~hide.store.Resolved` new version."""
    from hide.layers import export_layer
    from hide.registry import Registry

    reg = registry if isinstance(registry, Registry) else Registry(registry)
    tensors, manifest = export_layer(layer, name=name, training=training, results=results)
    return reg.publish(manifest["kind"], name, tensors, manifest)
