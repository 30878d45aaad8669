"""The composer: do a planner and a controller fit, and the composed agent that records the answer.

Compatibility is semantic, not equality of spaces (``docs/design.md``): the subgoal's dims, frame and
units must agree, the bounds must overlap, the planner's reach threshold must not be finer than what
the controller was trained to reach, and both must live at the same scale (maze cell size, subgoal
range). What the two interfaces declare — cell sizes, the controller's trained subgoal range, its body's
footprint, its task's free floor around the grid, what the planner learned about its own body — is
enough to derive an :class:`Adapter` (:func:`derive_adapter`: scale, clearance, reach, margin), which
``hide compose`` inserts by default, prints field by field with the reason, and records in the agent's
manifest (``docs/composition.md``); it is never applied without being recorded.

A composed agent (``agent/<name>/<version>``) is a normal artifact whose manifest references its two
layers by kind/name/version **and** sha256 (field ``layers``) and records ``config.adapter`` and
``config.horizon``. Its ``model.safetensors`` holds no tensors: the weights live once, in the layer
versions, and loading an agent checks that those still hash to what was composed. Its ``__metadata__``
seals the composition (:data:`COMPOSITION_KEY`: layer refs + sha256s, adapter, horizon as JSON), so the
agent's own sha256 identifies it and an edited manifest is detected.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from hide.artifact import Artifact, ArtifactError, load_artifact, make_manifest
from hide.interface import InterfaceSpec
from hide.refs import STABLE, Ref, RefError, validate_name
from hide.store import Resolved, Store

AGENT_LAYER_TYPE = "hide.agent.hierarchical"
COMPOSITION_KEY = "hide.composition"
"""``__metadata__`` key of an agent's weights file sealing its composition (so its sha256 identifies it)."""
SCALE_TOLERANCE = 4.0
"""Subgoal ranges whose widths differ by more than this factor are taken to be at different scales."""
_REL = 1e-6


@dataclass(frozen=True)
class Mismatch:
    """One reason a planner and a controller do not fit: the field, both values and why it matters."""

    field: str
    planner_value: Any
    controller_value: Any
    why: str

    def to_dict(self) -> dict[str, Any]:
        return {"field": self.field, "planner": self.planner_value, "controller": self.controller_value,
                "why": self.why}


def _whole(value: Any) -> Any:
    """A manifest's whole number (JSON may spell 1 as 1.0); anything else is left for validation to refuse."""
    return int(value) if isinstance(value, float) and value.is_integer() else value


@dataclass(frozen=True)
class Adapter:
    """An explicit unit change between the controller's world and the planner's world.

    ``planner_xy = scale * controller_xy + offset``: ``scale`` is planner metres per controller metre
    (4 m maze cells planning for 0.05 m table cells: 80), as
    :class:`hide.hierarchy.HierarchicalAgent` expects. ``offset`` is in planner metres (0 when
    both worlds are centred on the maze, our convention). ``clearance`` (controller metres) grows the
    planner's obstacles before it plans — the configuration space of a body that is not a point at the
    planner's scale (the arm's 5 cm cube under a planner trained for a ball in 4 m cells: 2.5 cm).
    ``reach`` (controller metres, 0 = no limit) is the longest relative subgoal the controller is handed:
    a farther one is shortened along its direction (the controller chases a point ``reach`` ahead on the
    way to it) — for a controller trained on nearer subgoals than the planner emits (the ant's, under the
    ball's planner). ``margin`` (cells) tells the planner about free floor around the layout: it plans on
    the layout inside a ring of that many free cells (:meth:`hide.agents.maze.Layout.padded`) — the arm's
    table reaches 2.5 cells beyond its 9 × 9 grid, so a cube may pass along the grid's edge with room.
    """

    scale: float = 1.0
    offset: tuple[float, ...] = (0.0, 0.0)
    clearance: float = 0.0
    reach: float = 0.0
    margin: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale > 0):
            raise ArtifactError(f"adapter scale must be a positive finite number, got {self.scale!r}")
        if not all(math.isfinite(o) for o in self.offset):
            raise ArtifactError(f"adapter offset must be finite, got {self.offset!r}")
        if not (isinstance(self.clearance, (int, float)) and math.isfinite(self.clearance) and self.clearance >= 0):
            raise ArtifactError(f"adapter clearance must be a finite number >= 0 metres, got {self.clearance!r}")
        if not (isinstance(self.reach, (int, float)) and math.isfinite(self.reach) and self.reach >= 0):
            raise ArtifactError(f"adapter reach must be a finite number >= 0 metres, got {self.reach!r}")
        if isinstance(self.margin, bool) or not isinstance(self.margin, int) or not 0 <= self.margin <= 16:
            raise ArtifactError(f"adapter margin must be a whole number of cells in 0..16, got {self.margin!r}")

    def to_planner(self, xy: np.ndarray) -> np.ndarray:
        """Controller-world point(s) → planner world."""
        return np.asarray(xy, dtype=np.float64) * self.scale + np.asarray(self.offset)

    def to_controller(self, xy: np.ndarray) -> np.ndarray:
        """Planner-world point(s) → controller world."""
        return (np.asarray(xy, dtype=np.float64) - np.asarray(self.offset)) / self.scale

    def to_dict(self) -> dict[str, Any]:
        out = {"type": "scale_offset", "scale": float(self.scale), "offset": [float(o) for o in self.offset]}
        if self.clearance:
            out["clearance"] = float(self.clearance)
        if self.reach:
            out["reach"] = float(self.reach)
        if self.margin:
            out["margin"] = int(self.margin)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Adapter:
        if data.get("type", "scale_offset") != "scale_offset":
            raise ArtifactError(f"unknown adapter type {data.get('type')!r}; this hide knows 'scale_offset'")
        unknown = set(data) - {"type", "scale", "offset", "clearance", "reach", "margin"}
        if unknown:  # a newer hide's adapter: refuse rather than act without part of it
            raise ArtifactError(f"adapter fields {sorted(unknown)} are unknown to this hide; upgrade it")
        return cls(float(data["scale"]), tuple(float(o) for o in data.get("offset", (0.0, 0.0))),
                   float(data.get("clearance", 0.0)), float(data.get("reach", 0.0)), _whole(data.get("margin", 0)))

    @property
    def is_identity(self) -> bool:
        return (abs(self.scale - 1.0) <= _REL and not any(self.offset) and not self.clearance and not self.reach
                and not self.margin)


def _widths(bounds: tuple[tuple[float, float], ...]) -> list[float]:
    return [float(hi - lo) for lo, hi in bounds]


def check_compatibility(planner: InterfaceSpec, controller: InterfaceSpec,
                        adapter: Adapter | None = None) -> list[Mismatch]:
    """Every reason ``planner`` cannot drive ``controller`` (through ``adapter`` if given); empty = fits."""
    out: list[Mismatch] = []
    ps, cs = planner.subgoal, controller.subgoal
    scale = adapter.scale if adapter else 1.0
    offset = list(adapter.offset) if adapter else [0.0] * len(ps.dims)
    if planner.kind != "planner":
        out.append(Mismatch("kind", planner.kind, controller.kind, "the first layer must be a planner"))
    if controller.kind != "controller":
        out.append(Mismatch("kind", planner.kind, controller.kind, "the second layer must be a controller"))
    if planner.grid is None:
        out.append(Mismatch("grid", None, "-",
                            "a planner must declare the grid it reads (cell size, pixels)"))
    if controller.action is None:
        out.append(Mismatch("action", "-", None, "a controller must declare its action (dim, bounds)"))
    rank = planner.grid.rank if planner.grid is not None else None
    if rank is not None and rank != len(cs.dims):
        p_units, c_units = planner.grid.units, cs.units
        out.append(Mismatch("grid.rank", rank, len(cs.dims),
                            f"a {rank}-D planner (a {rank}-D grid in {p_units}) emits {rank}-component subgoals "
                            f"({', '.join(ps.dims)}); this controller takes {len(cs.dims)}-component goals "
                            f"({', '.join(cs.dims)} in {c_units}); compose it with a controller of a "
                            f"{rank}-D goal space"))
        return out  # dims, units and bounds differ too, for the same reason
    if tuple(ps.dims) != tuple(cs.dims):
        out.append(Mismatch("subgoal.dims", list(ps.dims), list(cs.dims),
                            "the controller's goal must have the components the planner's subgoal has"))
    if ps.frame != cs.frame:
        out.append(Mismatch("subgoal.frame", ps.frame, cs.frame,
                            "a relative subgoal read as absolute (or vice versa) sends the body elsewhere"))
    if ps.units != cs.units:
        out.append(Mismatch("subgoal.units", ps.units, cs.units,
                            "subgoals would be read in the wrong units; re-export one layer in the "
                            "other's units"))
    if out:
        return out  # bounds and scale comparisons are meaningless across different dims/frames/units

    if len(offset) != len(ps.dims):
        out.append(Mismatch("adapter.offset", list(offset), list(ps.dims), "one offset per subgoal dim"))
        return out
    mapped = [((lo - o) / scale, (hi - o) / scale) for (lo, hi), o in zip(ps.bounds, offset, strict=True)]
    for dim, (plo, phi), (clo, chi) in zip(ps.dims, mapped, cs.bounds, strict=True):
        if max(plo, clo) > min(phi, chi):
            out.append(Mismatch(f"subgoal.bounds[{dim}]", [plo, phi], [clo, chi],
                                "no subgoal the planner can emit lies in the range the controller was "
                                "trained on"))
    ratios = [pw / cw for pw, cw in zip(_widths(tuple(mapped)), _widths(cs.bounds), strict=True) if cw > 0]
    p_cell = planner.grid.cell_size / scale if planner.grid else None
    c_cell = _controller_cell_size(controller)
    hint = _adapter_hint(planner, controller, adapter)
    if p_cell is not None and c_cell is not None and abs(p_cell - c_cell) > _REL * max(p_cell, c_cell):
        out.append(Mismatch("grid.cell_size", p_cell, c_cell,
                            f"the planner was trained on {p_cell:g} m cells, the controller's task has "
                            f"{c_cell:g} m cells: distances would be off by {p_cell / c_cell:g}×{hint}"))
    elif ratios and (max(ratios) > SCALE_TOLERANCE or min(ratios) < 1 / SCALE_TOLERANCE):
        worst = max(ratios, key=lambda r: abs(math.log(r)))
        out.append(Mismatch("subgoal.scale", [list(b) for b in mapped], [list(b) for b in cs.bounds],
                            f"the planner's subgoal range is {worst:.3g}× "
                            f"the controller's: the layers live at different scales{hint}"))
    p_thr = ps.threshold / scale
    if p_thr < cs.threshold * (1 - _REL):
        out.append(Mismatch("subgoal.threshold", p_thr, cs.threshold,
                            f"the planner counts a subgoal as reached within {p_thr:g} {ps.units}, "
                            f"finer than the {cs.threshold:g} {cs.units} the controller was trained "
                            "to reach"))
    return out


def _adapter_hint(planner: InterfaceSpec, controller: InterfaceSpec, adapter: Adapter | None) -> str:
    if adapter is not None:
        return f" (with adapter scale={adapter.scale:g})"
    proposal = propose_adapter(planner, controller)
    return f"; the derived adapter (--adapter auto) would insert scale={proposal.scale:g}" if proposal else ""


ADAPTER_FIELDS = ("scale", "clearance", "reach", "margin")
"""The adapter fields the composer derives from two interfaces (:func:`derive_adapter`)."""


@dataclass(frozen=True)
class Derivation:
    """Why one adapter field has its value: ``source`` is ``derived`` (from the interfaces), ``flag`` (given
    by the user, overriding what was derived) or ``strict`` (``--strict``: no adapter allowed)."""

    field: str
    value: float | int
    why: str
    source: str = "derived"

    def to_dict(self) -> dict[str, Any]:
        return {"field": self.field, "value": self.value, "source": self.source, "why": self.why}

    def line(self) -> str:
        """One line for the CLI: ``reach = 0.08 (derived): ...``."""
        return f"{self.field} = {self.value:g} ({self.source}): {self.why}"


def _extra_number(spec: InterfaceSpec, key: str) -> float | None:
    value = spec.extra.get(key)
    return float(value) if isinstance(value, (int, float)) and not isinstance(value, bool) else None


def _controller_cell_size(spec: InterfaceSpec) -> float | None:
    # Controllers carry the cell size of the task they were trained in as extra metadata (optional).
    return _extra_number(spec, "cell_size")


def controller_reach(spec: InterfaceSpec) -> float:
    """The distance (controller units) up to which a controller was trained to reach subgoals: its declared
    ``extra["reach"]``, else the half width of the narrowest dim of its trained ``subgoal.bounds`` (the
    largest circle inside the trained box)."""
    declared = _extra_number(spec, "reach")
    if declared is not None:
        return declared
    return min((hi - lo) / 2 for lo, hi in spec.subgoal.bounds)


def learned_facts(planner: InterfaceSpec, controller: InterfaceSpec) -> set[str]:
    """The facts (``reach``, ``clearance``) the planner declares it learned about the controller's body:
    ``extra["learned"]`` counts only for a controller of the body the planner was trained with."""
    learned = planner.extra.get("learned") or []
    if planner.body != controller.body or not isinstance(learned, (list, tuple)):
        return set()
    return {str(v) for v in learned}


def _derive_scale(planner: InterfaceSpec, controller: InterfaceSpec) -> Derivation | None:
    """The scale, or ``None`` when something other than scale (dims, frame, units) differs."""
    ps, cs = planner.subgoal, controller.subgoal
    if tuple(ps.dims) != tuple(cs.dims) or ps.frame != cs.frame or ps.units != cs.units:
        return None
    c_cell = _controller_cell_size(controller)
    if planner.grid is not None and c_cell:
        scale = float(f"{planner.grid.cell_size / c_cell:.4g}")
        why = (f"the planner was trained on {planner.grid.cell_size:g} m cells, the controller's task has "
               f"{c_cell:g} m cells")
    else:
        ratios = [pw / cw for pw, cw in zip(_widths(ps.bounds), _widths(cs.bounds), strict=True)
                  if cw > 0 and pw > 0]
        scale = float(f"{float(np.exp(np.mean(np.log(ratios)))):.4g}") if ratios else 1.0
        # geometric mean: symmetric in both directions; within the tolerance the ranges are one scale
        if 1 / SCALE_TOLERANCE <= scale <= SCALE_TOLERANCE:
            return Derivation("scale", 1.0, "the controller declares no cell size; the subgoal ranges "
                                            f"differ by less than {SCALE_TOLERANCE:g}x: one scale")
        why = "the controller declares no cell size; ratio of the subgoal ranges"
    if abs(scale - 1.0) <= 1e-3:
        return Derivation("scale", 1.0, why + ": the same scale")
    return Derivation("scale", scale, why)


def _derive_clearance(planner: InterfaceSpec, controller: InterfaceSpec, scale: float) -> Derivation:
    footprint = _extra_number(controller, "footprint_radius")
    if "clearance" in learned_facts(planner, controller):
        return Derivation("clearance", 0.0, f"the planner declares it learned the {controller.body}'s clearance")
    if not footprint:
        return Derivation("clearance", 0.0, "the controller declares no footprint radius")
    px = footprint * scale / planner.grid.metres_per_pixel if planner.grid else None
    # A free pixel's centre is at least 1 px from a wall pixel's centre: up to half a pixel grows nothing.
    return Derivation("clearance", footprint,
                      f"the {controller.body}'s footprint radius ({footprint:g} {controller.subgoal.units}"
                      + (f", {px:.3g} planner px" if px is not None else "")
                      + (": at most half a pixel, it closes no free pixel" if px is not None and px <= 0.5 else "")
                      + f"); the planner was trained with the {planner.body}"
                      + ("" if planner.body != controller.body else " and declares no learned clearance"))


def _derive_reach(planner: InterfaceSpec, controller: InterfaceSpec, scale: float) -> Derivation:
    if "reach" in learned_facts(planner, controller):
        return Derivation("reach", 0.0, f"the planner declares it learned the {controller.body}'s reach")
    reach = controller_reach(controller)
    farthest = max(max(abs(lo), abs(hi)) for lo, hi in planner.subgoal.bounds) / scale
    units = controller.subgoal.units
    if farthest <= reach * (1 + _REL):
        return Derivation("reach", 0.0, f"the planner's subgoals (up to {farthest:.3g} {units} per axis) lie "
                                        f"within the controller's trained reach {reach:g} {units}")
    source = "declared reach" if _extra_number(controller, "reach") is not None else "trained subgoal bounds"
    return Derivation("reach", float(f"{reach:.4g}"),
                      f"the planner emits subgoals up to {farthest:.3g} {units} per axis, the controller was "
                      f"trained to reach {reach:g} {units} ({source})")


def _derive_margin(controller: InterfaceSpec) -> Derivation:
    free = _extra_number(controller, "free_margin")
    cell = _controller_cell_size(controller)
    if not free or not cell:
        return Derivation("margin", 0, "the controller's task declares no free floor around its grid")
    footprint = _extra_number(controller, "footprint_radius") or 0.0
    cells = max(0, min(16, math.floor((free - 2 * footprint) / cell + 1e-9)))
    return Derivation("margin", cells,
                      f"the task has {free:g} m of free floor past its grid ({free / cell:g} cells of "
                      f"{cell:g} m); whole cells that keep the body (radius {footprint:g} m) one radius "
                      "clear of the floor's edge")


def derive_adapter(planner: InterfaceSpec, controller: InterfaceSpec) -> tuple[Adapter | None, list[Derivation]]:
    """The adapter two interfaces call for, and one :class:`Derivation` (value and why) per field.

    - ``scale``: planner cell size / the controller's task cell size (``extra["cell_size"]``), else the
      ratio of the subgoal ranges when they differ by more than :data:`SCALE_TOLERANCE`;
    - ``clearance``: the controller's ``extra["footprint_radius"]`` (its body is not a point at the
      planner's scale), unless the planner declares it learned the clearance of that body;
    - ``reach``: :func:`controller_reach`, when the planner's subgoal bounds reach farther, unless the
      planner declares it learned the reach of that body;
    - ``margin``: the whole cells of the task's ``extra["free_margin"]`` that keep the body one footprint
      radius clear of the floor's edge: ``floor((free_margin − 2·footprint) / cell_size)``.

    The adapter is ``None`` when every field is neutral, or when something other than scale (dims, frame,
    units) differs — then no adapter helps and :func:`check_compatibility` says why.
    """
    scale = _derive_scale(planner, controller)
    if scale is None:
        return None, []
    clearance = _derive_clearance(planner, controller, scale.value)
    lines = [scale, clearance, _derive_reach(planner, controller, scale.value),
             _derive_margin(controller)]
    values = {d.field: d.value for d in lines}
    adapter = Adapter(float(values["scale"]), tuple(0.0 for _ in planner.subgoal.dims), float(values["clearance"]),
                      float(values["reach"]), int(values["margin"]))
    return (None if adapter.is_identity else adapter), lines


def propose_adapter(planner: InterfaceSpec, controller: InterfaceSpec) -> Adapter | None:
    """The adapter :func:`derive_adapter` derives (``None``: none needed, or none can help)."""
    return derive_adapter(planner, controller)[0]


# ------------------------------------------------------------------------------------------------
# composing with the registry
# ------------------------------------------------------------------------------------------------
@dataclass
class Composition:
    """The outcome of :func:`compose`: what was checked, what it found and, if saved, the new agent."""

    planner: Resolved
    controller: Resolved
    planner_interface: InterfaceSpec
    controller_interface: InterfaceSpec
    mismatches: list[Mismatch]
    adapter: Adapter | None
    proposed_adapter: Adapter | None = None
    horizon: int = 0
    agent: Resolved | None = None
    notes: list[str] = field(default_factory=list)
    derivation: list[Derivation] = field(default_factory=list)
    """One line per adapter field: its value, where it came from and why (:func:`derive_adapter`)."""
    stable: Resolved | None = None
    """After saving: what the agent name's bare reference (``@stable``) resolves to."""

    @property
    def ok(self) -> bool:
        return not self.mismatches

    def to_dict(self) -> dict[str, Any]:
        return {"ok": self.ok, "planner": self.planner.record(), "controller": self.controller.record(),
                "mismatches": [m.to_dict() for m in self.mismatches],
                "adapter": self.adapter.to_dict() if self.adapter else None,
                "proposed_adapter": self.proposed_adapter.to_dict() if self.proposed_adapter else None,
                "derivation": [d.to_dict() for d in self.derivation],
                "horizon": self.horizon, "notes": list(self.notes),
                "agent": self.agent.record() if self.agent else None,
                "stable": self.stable.record() if self.stable else None}


def _interface(resolved: Resolved) -> InterfaceSpec:
    try:
        return InterfaceSpec.from_dict(resolved.manifest["interface"])
    except (ValueError, TypeError) as exc:
        raise ArtifactError(f"{resolved.ref}: manifest interface is unreadable: {exc}") from exc


def _chosen_adapter(adapter: Adapter | str | None, p: InterfaceSpec, c: InterfaceSpec,
                    overrides: dict[str, float | int], strict: bool) -> tuple[Adapter | None, list[Derivation]]:
    """The adapter to use and the per-field derivation, from the ``adapter`` argument and the flags."""
    if adapter not in (None, "none", "auto") and not isinstance(adapter, Adapter):
        raise ArtifactError(f"unknown adapter {adapter!r}; use 'auto', 'none' or a scale (--scale X)")
    if strict and (isinstance(adapter, Adapter) or overrides):
        raise RefError("--strict refuses every adapter; drop --scale/--reach/--margin/--clearance")
    derived, lines = derive_adapter(p, c)
    if strict:
        return None, [replace(d, source="strict") for d in lines]
    if adapter is None or adapter == "none":
        chosen, lines = None, []
    elif adapter == "auto":
        chosen = derived
    else:  # an explicit Adapter: every field is the user's
        chosen = adapter
        lines = [Derivation(f, getattr(adapter, f), "given explicitly", "flag") for f in ADAPTER_FIELDS]
    if overrides:
        chosen = replace(chosen or Adapter(offset=tuple(0.0 for _ in p.subgoal.dims)), **overrides)
        given = {f: Derivation(f, v, "given by the user (overrides the derivation)", "flag")
                 for f, v in overrides.items()}
        lines = [given.pop(d.field, d) for d in lines] + list(given.values())
    if chosen is not None and chosen.is_identity:
        chosen = None
    return chosen, lines


def check_pair(registry: Store, planner_ref: str | Ref, controller_ref: str | Ref,
               adapter: Adapter | str | None = None, horizon: int | None = None,
               reach: float | None = None, margin: int | None = None,
               clearance: float | None = None, strict: bool = False, scale: float | None = None) -> Composition:
    """Resolve and verify both layers (sha256, schema) and check that they fit; saves nothing.

    ``adapter``: ``None``/``"none"`` (no adapter), ``"auto"`` (the one :func:`derive_adapter` derives from the
    two interfaces) or an explicit :class:`Adapter`. ``scale`` (planner metres per controller metre), ``reach``
    and ``clearance`` (controller metres) and ``margin`` (cells) override those fields. ``strict``: refuse any
    adapter — a pair that needs one gets a mismatch per field the derivation would set."""
    p_res = registry.resolve(planner_ref, "planner")
    c_res = registry.resolve(controller_ref, "controller")
    for res in (p_res, c_res):
        load_artifact(res.path)  # integrity before semantics: a tampered layer is refused here
    p, c = _interface(p_res), _interface(c_res)
    overrides = {k: v for k, v in (("scale", None if scale is None else float(scale)),
                                   ("reach", None if reach is None else float(reach)), ("margin", margin),
                                   ("clearance", None if clearance is None else float(clearance))) if v is not None}
    chosen, lines = _chosen_adapter(adapter, p, c, overrides, strict)
    mismatches = check_compatibility(p, c, chosen)
    if strict:
        named = {m.field for m in mismatches}
        mismatches += [Mismatch(f"adapter.{d.field}", d.value, None, f"--strict refuses an adapter: {d.why}")
                       for d in lines if d.value != (1.0 if d.field == "scale" else 0)
                       and not (d.field == "scale" and "grid.cell_size" in named)]
    proposed = propose_adapter(p, c) if chosen is None and mismatches else None
    h = int(horizon) if horizon is not None else int(c.horizon)
    if h < 1:
        raise ArtifactError(f"horizon must be >= 1, got {h}")
    notes = []
    if p.horizon != c.horizon:
        notes.append(f"planner trained with H={p.horizon}, controller with H={c.horizon}; "
                     f"the agent uses H={h}")
    if chosen is not None:
        units = c.subgoal.units  # rad for a joint-space controller
        notes.append(f"adapter: planner_xy = {chosen.scale:g} * controller_xy + {list(chosen.offset)}"
                     + (f"; obstacles grown by {chosen.clearance:g} {units}" if chosen.clearance else "")
                     + (f"; subgoals cut to {chosen.reach:g} {units} ahead" if chosen.reach else "")
                     + (f"; plans on {chosen.margin} free cell(s) around the layout" if chosen.margin else ""))
    return Composition(p_res, c_res, p, c, mismatches, chosen, proposed, h, notes=notes, derivation=lines)


def compose(registry: Store, planner_ref: str | Ref, controller_ref: str | Ref, name: str | None = None,
            adapter: Adapter | str | None = None, check_only: bool = False,
            horizon: int | None = None, reach: float | None = None, margin: int | None = None,
            clearance: float | None = None, strict: bool = False, promote: bool = False,
            results: dict[str, Any] | None = None, scale: float | None = None) -> Composition:
    """Check a planner/controller pair and, if it fits (and not ``check_only``), publish ``agent/<name>``.

    ``name`` defaults to ``<planner name>-<controller name>``; ``adapter``, the overrides and ``strict`` as
    in :func:`check_pair` (``"auto"`` derives the adapter from the interfaces). The manifest records the
    adapter (sealed) and its derivation. Publishing never moves what the name's bare reference resolves
    to (:meth:`Store.keep_stable`) unless ``promote``. ``results`` (eval records) go into the manifest.
    A pair that does not fit is returned with ``mismatches`` filled and nothing saved.
    """
    result = check_pair(registry, planner_ref, controller_ref, adapter, horizon, reach, margin, clearance, strict,
                        scale)
    agent_name = validate_name(name or f"{result.planner.name}-{result.controller.name}", "agent name")
    if check_only or not result.ok:
        return result
    manifest = make_manifest(
        kind="agent", name=agent_name, layer_type=AGENT_LAYER_TYPE,
        config={"horizon": result.horizon, "adapter": result.adapter.to_dict() if result.adapter else None},
        interface={"planner": result.planner_interface.to_dict(),
                   "controller": result.controller_interface.to_dict()},
        layers={"planner": result.planner.record(), "controller": result.controller.record()},
        training={}, results=results or {}, derivation=[d.to_dict() for d in result.derivation],
    )
    with registry.keep_stable("agent", agent_name):
        result.agent = registry.publish("agent", agent_name, {}, manifest,
                                        metadata=composition_metadata(manifest["layers"], manifest["config"]))
    if promote:
        registry.alias(result.agent.ref, STABLE)
    result.stable = registry.resolve(Ref("agent", agent_name, STABLE))
    return result


def composition_metadata(layers: dict[str, dict[str, Any]], config: dict[str, Any]) -> dict[str, str]:
    """The agent weights file's ``__metadata__``: its layer references and config as one JSON string.

    An agent holds no tensors, so without this every agent would hash alike; sealed here, the sha256
    identifies the composition and :func:`verify_agent` detects a manifest edited after composing.
    Anyone writing an agent artifact (``compose``, ``hide publish --to``) must encode it with this.
    """
    return {COMPOSITION_KEY: json.dumps(_composition(layers, config), sort_keys=True, separators=(",", ":"))}


def _composition(layers: dict[str, dict[str, Any]], config: dict[str, Any]) -> dict[str, Any]:
    keep = ("kind", "name", "version", "sha256")
    return {"layers": {role: {k: rec.get(k) for k in keep} for role, rec in layers.items()},
            "adapter": config.get("adapter"), "horizon": config.get("horizon")}


# ------------------------------------------------------------------------------------------------
# loading composed agents
# ------------------------------------------------------------------------------------------------
def verify_agent(registry: Store, artifact: Artifact, *, build: bool = True) -> tuple[Artifact, Artifact]:
    """Check an agent artifact's references: each layer exists and still hashes to the recorded sha256."""
    manifest = artifact.manifest
    if manifest.get("kind") != "agent":
        raise ArtifactError(f"expected an agent artifact, got a {manifest.get('kind')}")
    if manifest.get("layer_type") != AGENT_LAYER_TYPE:
        raise ArtifactError(f"unknown agent type {manifest.get('layer_type')!r}; expected {AGENT_LAYER_TYPE}")
    if artifact.tensors:
        raise ArtifactError(f"agent {manifest.get('name')} carries tensors ({', '.join(artifact.tensors)}); "
                            "composed agents reference their layers and hold no weights")
    layers = manifest.get("layers")
    if not isinstance(layers, dict) or set(layers) != {"planner", "controller"}:
        raise ArtifactError(f"agent {manifest.get('name')}: 'layers' must reference a planner and a "
                            "controller")
    sealed = artifact.metadata.get(COMPOSITION_KEY)
    if sealed is not None:
        # Agents written before the seal existed have none; when present it must match the manifest.
        try:
            same = json.loads(sealed) == _composition(layers, manifest.get("config") or {})
        except json.JSONDecodeError:
            same = False
        if not same:
            raise ArtifactError(f"agent {manifest.get('name')}: manifest layers/adapter/horizon differ from "
                                "the composition sealed in its model.safetensors; the manifest was edited")
    out = []
    for role in ("planner", "controller"):
        rec = layers[role]
        try:
            ref = Ref(role, validate_name(rec["name"]), int(rec["version"]))
            want = str(rec["sha256"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ArtifactError(f"agent {manifest.get('name')}: malformed {role} reference {rec!r}") from exc
        if rec.get("kind", role) != role:
            raise ArtifactError(f"agent {manifest.get('name')}: its {role} reference names a "
                                f"{rec.get('kind')}")
        resolved = registry.resolve(ref)
        if resolved.sha256 != want:
            raise ArtifactError(f"agent {manifest.get('name')} was composed with {ref} sha256 {want}, "
                                f"but the registry's {ref} has sha256 {resolved.sha256}; recompose the agent")
        layer_artifact = load_artifact(resolved.path, expected_sha256=want)
        if build:
            from hide.layers import build_layer

            build_layer(layer_artifact)
        out.append(layer_artifact)
    return out[0], out[1]


def _make_agent(planner: Any, controller: Any, adapter: Adapter | None, horizon: int | None) -> Any:
    from hide.hierarchy import HierarchicalAgent  # the lead's module; heavy deps stay lazy

    if adapter is not None and any(adapter.offset):
        # HierarchicalAgent applies the scale only; refuse rather than drop an offset silently.
        raise ArtifactError(f"adapter offset {list(adapter.offset)} is not supported by HierarchicalAgent")
    return HierarchicalAgent(planner, controller, adapter=adapter, horizon=horizon)


def open_agent(registry: Store, ref: str | Ref) -> tuple[Any, Resolved, list[dict[str, Any]]]:
    """Load a composed agent: (``HierarchicalAgent``, the agent's resolved version, layer records)."""
    from hide.layers import build_layer

    resolved = registry.resolve(ref, "agent")
    artifact = registry.load(resolved.ref)
    p_art, c_art = verify_agent(registry, artifact, build=False)
    config = artifact.manifest.get("config") or {}
    adapter = Adapter.from_dict(config["adapter"]) if config.get("adapter") else None
    agent = _make_agent(build_layer(p_art), build_layer(c_art), adapter, config.get("horizon"))
    records = [resolved.record(), *(dict(artifact.manifest["layers"][r]) for r in ("planner", "controller"))]
    return agent, resolved, records


def load_agent(registry: Store, ref: str | Ref) -> Any:
    """The ``HierarchicalAgent`` a composed ``agent/...`` reference names, layer sha256s verified."""
    return open_agent(registry, ref)[0]


def assemble(registry: Store, planner_ref: str | Ref, controller_ref: str | Ref,
             adapter: Adapter | str | None = None, horizon: int | None = None,
             reach: float | None = None, margin: int | None = None,
             clearance: float | None = None, strict: bool = False,
             scale: float | None = None) -> tuple[Any, Composition, list[dict[str, Any]]]:
    """An in-memory agent from two layers (``hide eval --planner P --controller C``); nothing is saved.

    Arguments as :func:`check_pair`. Raises :class:`CompositionError` listing the mismatches when the pair
    does not fit.
    """
    result = check_pair(registry, planner_ref, controller_ref, adapter, horizon, reach, margin, clearance, strict,
                        scale)
    if not result.ok:
        raise CompositionError(result)
    from hide.layers import build_layer

    agent = _make_agent(build_layer(registry.load(result.planner.ref)),
                        build_layer(registry.load(result.controller.ref)), result.adapter, result.horizon)
    return agent, result, [result.planner.record(), result.controller.record()]


class CompositionError(ArtifactError):
    """A pair that does not fit; ``composition.mismatches`` holds the structured diff."""

    def __init__(self, composition: Composition) -> None:
        self.composition = composition
        fields = ", ".join(m.field for m in composition.mismatches)
        super().__init__(f"{composition.planner.ref} does not fit {composition.controller.ref}: {fields}")


# ------------------------------------------------------------------------------------------------
# the compatibility matrix (`hide compat`, GET /v1/compat)
# ------------------------------------------------------------------------------------------------
def _measured(registry: Store, planner: Resolved, controller: Resolved) -> list[dict[str, Any]]:
    """Success rates recorded in manifests for this pair: every agent composed of these two layers (same
    names and weights sha256, whatever the version — a corrected manifest keeps its weights), and the
    layers' own results when they are one training run's pair. Sets without a ``success_rate`` are skipped."""
    out: list[dict[str, Any]] = []
    want = ((planner.name, planner.sha256), (controller.name, controller.sha256))

    def sets(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
        return {name: {"success_rate": r["success_rate"], "episodes": r.get("episodes")}
                for name, r in (results.get("sets") or {}).items()
                if isinstance(r, dict) and isinstance(r.get("success_rate"), (int, float))}

    for entry in registry.list("agent"):
        for version in entry.versions:
            agent = registry.resolve(Ref("agent", entry.name, version))
            layers = agent.manifest.get("layers") or {}
            got = tuple(((layers.get(role) or {}).get("name"), (layers.get(role) or {}).get("sha256"))
                        for role in ("planner", "controller"))
            found = sets(agent.manifest.get("results") or {})
            if got == want and found:
                out.append({"source": str(agent.ref), "adapter": (agent.manifest.get("config") or {}).get("adapter"),
                            "command": (agent.manifest.get("results") or {}).get("command"), "sets": found})
    p_cmd = (planner.manifest.get("training") or {}).get("command")
    if p_cmd and p_cmd == (controller.manifest.get("training") or {}).get("command"):
        found = sets(planner.manifest.get("results") or {})
        if found:
            out.append({"source": f"{planner.ref} + {controller.ref} (one training run)", "adapter": None,
                        "command": (planner.manifest.get("results") or {}).get("command"), "sets": found})
    return out


def compat_matrix(registry: Store) -> dict[str, Any]:
    """Every planner × controller of ``registry`` (each name at what its bare reference resolves to): whether
    they fit as they are, whether they fit through the derived adapter, that adapter with its derivation, and
    the success rates manifests record for the pair. Plain JSON (``hide compat --json``, ``GET /v1/compat``).
    Cost: one interface check per pair, one manifest read per agent version per pair."""
    planners = [registry.resolve(Ref("planner", e.name, bare=True)) for e in registry.list("planner")]
    controllers = [registry.resolve(Ref("controller", e.name, bare=True)) for e in registry.list("controller")]
    pairs = []
    for p in planners:
        for c in controllers:
            strict = check_pair(registry, p.ref, c.ref, strict=True)
            derived = check_pair(registry, p.ref, c.ref, adapter="auto")
            pairs.append({"planner": p.record(), "controller": c.record(), "fits_as_is": strict.ok,
                          "fits": derived.ok, "adapter": derived.adapter.to_dict() if derived.adapter else None,
                          "derivation": [d.to_dict() for d in derived.derivation],
                          "mismatches": [m.to_dict() for m in derived.mismatches],
                          "measured": _measured(registry, p, c)})
    return {"registry": str(registry.root), "planners": [str(p.ref) for p in planners],
            "controllers": [str(c.ref) for c in controllers], "pairs": pairs}
