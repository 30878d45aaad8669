"""Bodies: MuJoCo models written here (MJCF text built from a layout), their reset noise and the
split of their state into proprioception (controller) and world xy (planner).

``get_body("ball")`` / ``get_body("ant")`` / ``get_body("humanoid")`` return a
:class:`~hide.agents.bodies.base.Body`; its ``spec`` (:class:`~hide.agents.bodies.base.BodySpec`) names the
observation fields, the action bounds and the control period.
"""

from __future__ import annotations

from hide.agents.bodies.base import Binding, Body, BodySpec, wall_rectangles

BODY_NAMES = ("ball", "ant", "humanoid")

__all__ = ["BODY_NAMES", "Binding", "Body", "BodySpec", "get_body", "parse_physics", "wall_rectangles"]


def parse_physics(text: str) -> tuple[str, float, int]:
    """An integration scheme written ``INTEGRATOR:TIMESTEP:SUBSTEPS`` (``"RK4:0.02:10"``) as a tuple."""
    try:
        integrator, timestep, substeps = text.split(":")
        return integrator, float(timestep), int(substeps)
    except ValueError:
        raise ValueError(f"physics must read INTEGRATOR:TIMESTEP:SUBSTEPS such as RK4:0.02:10, "
                         f"got {text!r}") from None


def get_body(name: str, physics: str = "") -> Body:
    """A fresh body by name (``"ball"``, ``"ant"`` or ``"humanoid"``); ``physics`` (``INTEGRATOR:TIMESTEP:SUBSTEPS``,
    the ant only) overrides its integration scheme, ``""`` keeps the body's own."""
    if name == "ball":
        from hide.agents.bodies.ball import Ball

        if physics:
            raise ValueError(f"the ball has one integration scheme; got physics={physics!r}")
        return Ball()
    if name == "ant":
        from hide.agents.bodies.ant import Ant

        if not physics:
            return Ant()
        integrator, timestep, substeps = parse_physics(physics)
        return Ant(timestep=timestep, frame_skip=substeps, integrator=integrator)
    if name == "humanoid":
        from hide.agents.bodies.humanoid import Humanoid

        if physics:
            raise ValueError(f"the humanoid has one integration scheme; got physics={physics!r}")
        return Humanoid()
    raise ValueError(f"unknown body {name!r} (expected one of {', '.join(BODY_NAMES)})")
