"""Bodies: MuJoCo models written here (MJCF text built from a layout), their reset noise and the
split of their state into proprioception (controller) and world xy (planner).

``get_body("ball")`` / ``get_body("ant")`` return a :class:`~agents.bodies.base.Body`; its ``spec``
(:class:`~agents.bodies.base.BodySpec`) names the observation fields, the action bounds and the
control period.
"""

from __future__ import annotations

from agents.bodies.base import Binding, Body, BodySpec, wall_rectangles

BODY_NAMES = ("ball", "ant")

__all__ = ["BODY_NAMES", "Binding", "Body", "BodySpec", "get_body", "wall_rectangles"]


def get_body(name: str) -> Body:
    """A fresh body by name (``"ball"`` or ``"ant"``)."""
    if name == "ball":
        from agents.bodies.ball import Ball

        return Ball()
    if name == "ant":
        from agents.bodies.ant import Ant

        return Ant()
    raise ValueError(f"unknown body {name!r} (expected one of {', '.join(BODY_NAMES)})")
