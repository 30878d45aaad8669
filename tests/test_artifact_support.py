"""Small real layers (nn.Modules following the layer protocol) and helpers shared by the registry tests.

They let the registry, composer and CLI tests run independently of the real planner's progress; the
real ``hide.controllers.ddpg.Controller`` is exercised too where it matters. No tests live here.
"""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from hide.interface import ActionSpec, GridSpec, InterfaceSpec, ObservationField, SubgoalSpec
from hide.layers import export_layer, register_layer_type
from hide.registry import Registry

REPO = Path(__file__).resolve().parents[1]
HIDE = REPO / ".venv" / "bin" / "hide"
PYTHON = REPO / ".venv" / "bin" / "python"


def _tuples(x: Any) -> Any:
    return tuple(_tuples(v) for v in x) if isinstance(x, (list, tuple)) else x


@dataclass(frozen=True)
class TinyPlannerConfig:
    hidden: int = 8
    cell_size: float = 4.0
    pixels_per_cell: int = 4
    bounds: tuple[tuple[float, float], ...] = ((-10.0, 10.0), (-10.0, 10.0))
    threshold: float = 0.5
    frame: str = "relative"
    units: str = "m"
    dims: tuple[str, ...] = ("x", "y")
    horizon: int = 40

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TinyPlannerConfig:
        return cls(**{k: _tuples(v) for k, v in data.items()})


class TinyPlanner(nn.Module):
    """A two-layer MLP 'planner': subgoal = tanh(MLP(goal − pose)) · bound; built via ``cls(Config)``."""

    LAYER_TYPE = "test.tiny.planner"

    def __init__(self, config: TinyPlannerConfig) -> None:
        super().__init__()
        self.config = config
        self.net = nn.Sequential(nn.Linear(2, config.hidden), nn.Tanh(), nn.Linear(config.hidden, 2))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(x)) * self.config.bounds[0][1]

    def interface(self) -> InterfaceSpec:
        c = self.config
        return InterfaceSpec(kind="planner", body="ball",
                             subgoal=SubgoalSpec(dims=c.dims, frame=c.frame, units=c.units, bounds=c.bounds,
                                                 threshold=c.threshold),
                             grid=GridSpec(cell_size=c.cell_size, pixels_per_cell=c.pixels_per_cell),
                             horizon=c.horizon)

    def plan(self, occupancy: np.ndarray, frame: Any, pos_xy: np.ndarray, goal_xy: np.ndarray) -> Any:
        """What HierarchicalAgent calls: an absolute subgoal a bounded step toward the goal."""
        delta = np.clip(np.asarray(goal_xy) - np.asarray(pos_xy), -4.0, 4.0)

        class Result:
            subgoal = delta
            absolute = np.asarray(pos_xy) + delta
            covariance = None

        return Result()


@dataclass(frozen=True)
class TinyControllerConfig:
    obs_dim: int = 4
    action_dim: int = 2
    hidden: int = 8
    body: str = "ball"
    bounds: tuple[tuple[float, float], ...] = ((-10.0, 10.0), (-10.0, 10.0))
    threshold: float = 0.5
    frame: str = "relative"
    units: str = "m"
    dims: tuple[str, ...] = ("x", "y")
    horizon: int = 40
    cell_size: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TinyControllerConfig:
        return cls(**{k: _tuples(v) for k, v in data.items()})


class TinyController(nn.Module):
    """A goal-conditioned MLP 'controller'; built via ``cls.from_config(dict)`` (the other protocol path)."""

    LAYER_TYPE = "test.tiny.controller"

    def __init__(self, config: TinyControllerConfig) -> None:
        super().__init__()
        self.config = config
        self.net = nn.Sequential(nn.Linear(config.obs_dim + 2, config.hidden), nn.Tanh(),
                                 nn.Linear(config.hidden, config.action_dim))
        self.register_buffer("scale", torch.ones(config.action_dim))

    @classmethod
    def from_config(cls, data: dict[str, Any]) -> TinyController:
        return cls(TinyControllerConfig.from_dict(data))

    def forward(self, obs: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.net(torch.cat([obs, goal], -1))) * self.scale

    def act(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self(torch.as_tensor(obs, dtype=torch.float32),
                        torch.as_tensor(goal, dtype=torch.float32)).numpy()

    def interface(self) -> InterfaceSpec:
        c = self.config
        extra = {"cell_size": c.cell_size} if c.cell_size is not None else {}
        return InterfaceSpec(kind="controller", body=c.body,
                             subgoal=SubgoalSpec(dims=c.dims, frame=c.frame, units=c.units, bounds=c.bounds,
                                                 threshold=c.threshold),
                             observation=(ObservationField("obs", c.obs_dim),),
                             action=ActionSpec(c.action_dim), control_period=0.1, horizon=c.horizon,
                             extra=extra)


def register_tiny() -> None:
    register_layer_type(TinyPlanner.LAYER_TYPE, TinyPlanner)
    register_layer_type(TinyController.LAYER_TYPE, TinyController)


def tiny_planner(seed: int = 0, **kw: Any) -> TinyPlanner:
    torch.manual_seed(seed)
    return TinyPlanner(replace(TinyPlannerConfig(), **kw))


def tiny_controller(seed: int = 1, **kw: Any) -> TinyController:
    torch.manual_seed(seed)
    return TinyController(replace(TinyControllerConfig(), **kw))


def publish_layer(reg: Registry, name: str, layer: nn.Module, **kw: Any) -> Any:
    tensors, manifest = export_layer(layer, name=name, **kw)
    return reg.publish(manifest["kind"], name, tensors, manifest)


def run_hide(*args: str, registry: Path | None = None, timeout: float = 120, **env: str) -> subprocess.CompletedProcess:
    """Call the installed ``hide`` script as a user would (a real subprocess)."""
    full_env = {**os.environ, **env}
    if registry is not None:
        full_env["HIDE_REGISTRY"] = str(registry)
    return subprocess.run([str(HIDE), *args], capture_output=True, text=True, timeout=timeout, env=full_env,
                          cwd=REPO)


__all__ = ["TinyPlanner", "TinyController", "register_tiny", "tiny_planner", "tiny_controller",
           "publish_layer", "run_hide", "PYTHON", "REPO", "sys"]
