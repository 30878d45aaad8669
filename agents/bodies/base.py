"""What every body shares: its spec record, the maze geometry written into its MJCF, the goal marker.

A *body* (ball, ant) knows three things: how to write its MuJoCo model for a maze layout
(:meth:`Body.model_xml`), how to put itself at a start position with the paper's reset noise
(:meth:`Body.reset`), and how to read its proprioception (:meth:`Body.bind` returns the fast readers
the environment calls every step). The environment (:mod:`agents.maze_env`) owns everything else.

Walls are static box geoms: maximal rectangles of wall cells merged into one box each (fewer geoms
→ fewer broad-phase pairs and no seams for a sliding body to catch on), 2 m tall like the paper's
(half sizes ``(w·S/2, h·S/2, 1.0)``). Walls and floor have ``contype=0, conaffinity=1`` and the body's
geoms ``contype=1, conaffinity=0``: MuJoCo then only tests body↔world pairs, never limb↔limb.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.maze import WALL, Layout

WALL_HALF_HEIGHT = 1.0
"""Walls are 2 m tall (the reference's ``maze_height · S`` with ``S = 4``)."""


@dataclass(frozen=True)
class BodySpec:
    """The interface of a body as a controller sees it (plain data, JSON-able via :meth:`to_dict`)."""

    name: str
    observation: tuple[tuple[str, int], ...]
    """Proprioceptive observation layout, in order: ``(field name, size)``. Never contains world xy."""
    action_dim: int
    action_low: float
    action_high: float
    control_period: float
    """Simulated seconds per environment step (``timestep · frame_skip``)."""
    timestep: float
    frame_skip: int
    integrator: str

    @property
    def obs_dim(self) -> int:
        return sum(size for _, size in self.observation)

    def observation_fields(self) -> tuple[Any, ...]:
        """The observation layout as ``hide_registry.interface.ObservationField`` records."""
        from hide_registry.interface import ObservationField

        return tuple(ObservationField(name, size) for name, size in self.observation)

    def action_spec(self) -> Any:
        """The action space as a ``hide_registry.interface.ActionSpec`` record."""
        from hide_registry.interface import ActionSpec

        return ActionSpec(self.action_dim, self.action_low, self.action_high)

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "observation": [list(f) for f in self.observation],
                "obs_dim": self.obs_dim, "action_dim": self.action_dim,
                "action_low": self.action_low, "action_high": self.action_high,
                "control_period": self.control_period, "timestep": self.timestep,
                "frame_skip": self.frame_skip, "integrator": self.integrator}


@dataclass(frozen=True)
class Binding:
    """Fast per-step readers for one compiled model + data pair (views, no copies, no lookups)."""

    observe: Callable[[], np.ndarray]
    """A fresh float64 array with the proprioceptive observation."""
    qpos: np.ndarray
    """View of ``data.qpos``; ``qpos[0:2]`` is the world xy for every body here."""
    qvel: np.ndarray
    ctrl: np.ndarray
    extra_info: Callable[[], dict[str, Any]] | None = None
    """Body-specific step info (the ant's ``flipped``); None if the body has none."""


class Body:
    """Base class; subclasses set :attr:`spec` and implement the three methods."""

    spec: BodySpec

    @property
    def name(self) -> str:
        return self.spec.name

    def model_xml(self, layout: Layout, cell_size: float) -> str:
        """MJCF text of the body in ``layout`` (walls, floor, camera, goal marker included)."""
        raise NotImplementedError

    def bind(self, model: Any, data: Any) -> Binding:
        """The per-step readers for ``model``/``data`` (compiled from :meth:`model_xml`)."""
        raise NotImplementedError

    def reset(self, model: Any, data: Any, rng: np.random.Generator, xy: tuple[float, float]) -> None:
        """Write the reset state (with the reference's noise) into ``data``, body centred at ``xy``."""
        raise NotImplementedError


# --- maze geometry shared by the bodies' MJCF --------------------------------------------------

def wall_rectangles(layout: Layout) -> list[tuple[int, int, int, int]]:
    """Cover the wall cells with disjoint rectangles ``(row0, col0, n_rows, n_cols)``.

    Horizontal runs of wall cells per row, then runs with identical column extent in consecutive
    rows are stacked into one rectangle. Not minimal in general, but a maze border becomes 4 boxes
    and the paper's complex maze 8 instead of 27 cells.
    """
    open_rects: dict[tuple[int, int], list[int]] = {}  # (col0, ncols) -> [row0, nrows]
    done: list[tuple[int, int, int, int]] = []
    for i, row in enumerate(layout.rows):
        runs = []
        j = 0
        while j < len(row):
            if row[j] == WALL:
                k = j
                while k < len(row) and row[k] == WALL:
                    k += 1
                runs.append((j, k - j))
                j = k
            else:
                j += 1
        still_open: dict[tuple[int, int], list[int]] = {}
        for run in runs:
            if run in open_rects:
                rect = open_rects.pop(run)
                rect[1] += 1
                still_open[run] = rect
            else:
                still_open[run] = [i, 1]
        done.extend((r0, c0, nr, nc) for (c0, nc), (r0, nr) in open_rects.items())
        open_rects = still_open
    done.extend((r0, c0, nr, nc) for (c0, nc), (r0, nr) in open_rects.items())
    return sorted(done)


def _f(x: float) -> str:
    return f"{x:.6g}"


def maze_world_xml(layout: Layout, cell_size: float, *, floor_contype: int = 0,
                   floor_conaffinity: int = 1) -> str:
    """Worldbody elements of the maze: light, floor, wall boxes, top-down camera, goal marker.

    The camera ``top`` is orthographic (``fovy`` is then the visible height in metres), placed above
    the maze centre looking down with +x to the right and +y up, so frames show the maze as the
    ``.maze`` text does (north row on top). The goal marker is a visual-only site whose square has
    half size 1 m: exactly the L∞ success box.
    """
    hx, hy = layout.extent(cell_size)
    parts = [
        '<light name="sun" directional="true" castshadow="false" pos="0 0 40" dir="0 0 -1" '
        'diffuse="0.8 0.8 0.8" specular="0.1 0.1 0.1"/>',
        f'<geom name="floor" type="plane" size="{_f(hx)} {_f(hy)} 0.1" material="floor" '
        f'contype="{floor_contype}" conaffinity="{floor_conaffinity}" condim="3"/>',
        f'<camera name="top" mode="fixed" pos="0 0 {_f(4 * max(hx, hy) + 10)}" xyaxes="1 0 0 0 1 0" '
        f'projection="orthographic" fovy="{_f(2 * max(hx, hy) * 1.02)}"/>',
        '<site name="goal" type="box" pos="0 0 0.02" size="1 1 0.02" rgba="0.9 0.15 0.15 0.6"/>',
    ]
    s = cell_size
    for k, (r0, c0, nr, nc) in enumerate(wall_rectangles(layout)):
        x0, y0 = layout.cell_center(r0, c0, s)  # centre of the rectangle's north-west cell
        cx, cy = x0 + (nc - 1) * s / 2, y0 - (nr - 1) * s / 2
        parts.append(f'<geom name="wall{k}" type="box" pos="{_f(cx)} {_f(cy)} {_f(WALL_HALF_HEIGHT)}" '
                     f'size="{_f(nc * s / 2)} {_f(nr * s / 2)} {_f(WALL_HALF_HEIGHT)}" material="wall" '
                     'contype="0" conaffinity="1" condim="3"/>')
    return "\n    ".join(parts)


def assets_xml(cell_size: float) -> str:
    """Materials and visual options; the floor checker squares are one maze cell wide."""
    rep = _f(1.0 / cell_size)  # texuniform repeats per metre; measured: one checker square per cell
    return f"""<asset>
    <texture name="grid" type="2d" builtin="checker" width="256" height="256" rgb1="0.82 0.84 0.86"
             rgb2="0.74 0.76 0.78"/>
    <material name="floor" texture="grid" texrepeat="{rep} {rep}" texuniform="true" reflectance="0"/>
    <material name="wall" rgba="0.12 0.13 0.17 1" specular="0" reflectance="0"/>
    <material name="body" rgba="0.95 0.6 0.15 1" reflectance="0"/>
  </asset>
  <visual>
    <quality shadowsize="0"/>
    <headlight ambient="0.25 0.25 0.25" diffuse="0.35 0.35 0.35" specular="0 0 0"/>
    <global offwidth="1024" offheight="1024"/>
  </visual>"""
