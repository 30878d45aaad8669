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
from hide.cards import RECORD as CARDS_RECORD
from hide.cards import adapter_key
from hide.interface import InterfaceSpec
from hide.refs import STABLE, Ref, RefError, parse_ref, validate_name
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
    reach = float(getattr(adapter, "reach", 0.0) or 0.0)
    if reach > 0:  # the adapter cuts every subgoal to `reach` ahead: that is the farthest the controller is sent
        mapped = [(max(lo, -reach), min(hi, reach)) for lo, hi in mapped]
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
    elif ratios and (max(ratios) > SCALE_TOLERANCE or (min(ratios) < 1 / SCALE_TOLERANCE and not reach)):
        # (with a reach cut a shorter range than the controller's is what was asked for; a longer one is not)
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
    picked: Pick | None = None
    """Where :func:`compose` picked the versions from the compatibility record (:func:`pick_pair`)."""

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
                "stable": self.stable.record() if self.stable else None,
                "picked": self.picked.to_dict() if self.picked else None}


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
            results: dict[str, Any] | None = None, scale: float | None = None, pick: bool = True) -> Composition:
    """Check a planner/controller pair and, if it fits (and not ``check_only``), publish ``agent/<name>``.

    ``name`` defaults to ``<planner name>-<controller name>``; ``adapter``, the overrides and ``strict`` as
    in :func:`check_pair` (``"auto"`` derives the adapter from the interfaces). The manifest records the
    adapter (sealed) and its derivation. Publishing never moves what the name's bare reference resolves
    to (:meth:`Store.keep_stable`) unless ``promote``. ``results`` (eval records) go into the manifest.
    A pair that does not fit is returned with ``mismatches`` filled and nothing saved.

    ``pick`` (default): a **bare** planner or controller reference (``--planner ball``) gets the versions with the
    best recorded validation result for this pair and these options (:func:`pick_pair`, the registry's
    compatibility record); ``result.picked`` and the first notes say what was picked and why. A reference with a
    version or alias (``planner/ball@6``) is kept as given; with no record the stable versions are used.
    """
    picked = None
    if pick:
        p_ref = planner_ref if isinstance(planner_ref, Ref) else parse_ref(planner_ref, "planner")
        c_ref = controller_ref if isinstance(controller_ref, Ref) else parse_ref(controller_ref, "controller")
        picked = pick_pair(registry, p_ref, c_ref, adapter=adapter, horizon=horizon, reach=reach, margin=margin,
                           clearance=clearance, strict=strict, scale=scale)
        if picked is not None:
            planner_ref, controller_ref = picked.planner, picked.controller
    result = check_pair(registry, planner_ref, controller_ref, adapter, horizon, reach, margin, clearance, strict,
                        scale)
    if picked is not None:
        result.picked = picked
        result.notes = [*picked.lines, *result.notes]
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


# ------------------------------------------------------------------------------------------------
# best by evidence: the compatibility record and the pick `hide compose` makes from it
# ------------------------------------------------------------------------------------------------
RECORD = CARDS_RECORD
"""The compatibility record at a registry's root (``models/compatibility.json``): measured success per
planner-version × controller-version pair, each entry with its sets, episodes, seeds, adapter, source file and
command. Derived from recorded result files (:func:`record_from_results`); it hashes nothing and moves nothing."""
RECORD_SCHEMA = "hide.compatibility/1"
PICK_RULE = ("the highest pooled validation success on the sets (same episodes and seed) that every compared pair "
             "was measured on; ties → the stable versions, then the lower versions; a version that a later one "
             "corrects (same weights, truer interface) is skipped; an explicit version or alias is never changed; "
             "a record counts only for the adapter and H it was measured with")


def load_record(registry: Store) -> list[dict[str, Any]]:
    """The entries of the compatibility record(s) of ``registry`` (every root it searches, first root first);
    ``[]`` where there is none. A record that is not this schema is an error, never silently skipped."""
    from pathlib import Path

    entries: list[dict[str, Any]] = []
    for root in getattr(registry, "roots", None) or [registry.root]:
        path = Path(root) / RECORD
        if not path.is_file():
            continue
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except json.JSONDecodeError as exc:
            raise ArtifactError(f"{path} is not valid JSON: {exc}") from exc
        if not isinstance(data, dict) or data.get("schema") != RECORD_SCHEMA or not isinstance(data.get("entries"),
                                                                                            list):
            raise ArtifactError(f"{path}: not a {RECORD_SCHEMA} record")
        entries += [e for e in data["entries"] if isinstance(e, dict)]
    return entries


def _adapter_key(adapter: dict[str, Any] | None) -> str:
    """An adapter as a comparable string (identity and ``None`` alike): :func:`hide.cards.adapter_key`."""
    return adapter_key(adapter)


def _superseded(registry: Store, kind: str, name: str) -> set[int]:
    """Versions of ``kind/name`` that a later version corrects (``manifest.corrects.from``)."""
    out = set()
    for version in registry.versions(kind, name):
        source = (registry.resolve(Ref(kind, name, version)).manifest.get("corrects") or {}).get("from")
        if isinstance(source, str) and "@" in source:
            base, _, v = source.partition("@")
            if base == f"{kind}/{name}" and v.isdigit():
                out.add(int(v))
    return out


@dataclass
class Candidate:
    """One planner × controller pair with validation evidence for the adapter and H it would be composed with."""

    planner: Resolved
    controller: Resolved
    sets: dict[tuple[str, int, Any], dict[str, Any]]
    """(set name, episodes, seed) → the entry's record of that set."""
    sources: list[str]

    @property
    def label(self) -> str:
        return f"{self.planner.ref} + {self.controller.ref}"

    def pooled(self, keys: list[tuple[str, int, Any]]) -> tuple[int, int]:
        return (sum(int(self.sets[k]["successes"]) for k in keys), sum(int(self.sets[k]["episodes"]) for k in keys))


@dataclass
class Pick:
    """What :func:`pick_pair` chose and why (``lines``), with every pair it compared."""

    planner: Ref
    controller: Ref
    lines: list[str]
    compared: list[dict[str, Any]] = field(default_factory=list)
    moved: bool = False
    """Whether the pick differs from what the bare references resolve to (the stable versions)."""

    def to_dict(self) -> dict[str, Any]:
        return {"planner": str(self.planner), "controller": str(self.controller), "moved": self.moved,
                "why": list(self.lines), "compared": self.compared, "rule": PICK_RULE}


def _candidate_sets(entries: list[dict[str, Any]]) -> tuple[dict[tuple[str, int, Any], dict[str, Any]], list[str]]:
    sets: dict[tuple[str, int, Any], dict[str, Any]] = {}
    sources: list[str] = []
    for entry in entries:
        for set_name, rec in (entry.get("sets") or {}).items():
            if (not isinstance(rec, dict) or not isinstance(rec.get("episodes"), int) or rec["episodes"] < 1
                    or not isinstance(rec.get("successes"), int) or not 0 <= rec["successes"] <= rec["episodes"]):
                continue
            sets.setdefault((set_name, rec["episodes"], rec.get("seed")), {**rec, "source": entry.get("source")})
        if entry.get("source") and entry["source"] not in sources:
            sources.append(str(entry["source"]))
    return sets, sources


def pick_pair(registry: Store, planner_ref: Ref, controller_ref: Ref, **options: Any) -> Pick | None:
    """For a bare planner and/or controller reference, the versions with the best recorded validation result.

    ``options`` are :func:`check_pair`'s (adapter, horizon, reach, margin, clearance, strict, scale): a record
    counts for a candidate pair only if it was measured with the adapter and H this composition would get. A
    side given with a version or alias (``planner/ball@6``) is kept as given. ``None`` when neither side is
    bare or no candidate has a validation record (then the stable versions are used, as before). The rule is
    :data:`PICK_RULE`."""
    if not (planner_ref.bare or controller_ref.bare):
        return None
    entries = [e for e in load_record(registry) if e.get("split") == "validation"]
    if not entries:
        return None
    stable_p, stable_c = registry.resolve(planner_ref, "planner"), registry.resolve(controller_ref, "controller")

    def side(ref: Ref, stable: Resolved) -> list[Resolved]:
        if not ref.bare:
            return [stable]
        skip = _superseded(registry, ref.kind, ref.name)
        return [registry.resolve(Ref(ref.kind, ref.name, v)) for v in registry.versions(ref.kind, ref.name)
                if v not in skip or v == stable.version]

    by_sha: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for e in entries:
        key = ((e.get("planner") or {}).get("sha256"), (e.get("controller") or {}).get("sha256"))
        by_sha.setdefault(key, []).append(e)  # type: ignore[arg-type]
    candidates: list[Candidate] = []
    for p in side(planner_ref, stable_p):
        for c in side(controller_ref, stable_c):
            found = by_sha.get((p.sha256, c.sha256))
            if not found:
                continue
            comp = check_pair(registry, p.ref, c.ref, **options)
            if not comp.ok:
                continue
            want = _adapter_key(comp.adapter.to_dict() if comp.adapter else None)
            same = [e for e in found if _adapter_key(e.get("adapter")) == want
                    and e.get("horizon") in (None, comp.horizon)]
            sets, sources = _candidate_sets(same)
            if sets:
                candidates.append(Candidate(p, c, sets, sources))
    if not candidates:
        return None

    def is_stable(cand: Candidate) -> bool:
        return cand.planner.ref == stable_p.ref and cand.controller.ref == stable_c.ref

    compared = sorted(candidates, key=lambda k: (not is_stable(k), k.planner.version, k.controller.version))
    dropped: list[Candidate] = []
    common = set.intersection(*(set(k.sets) for k in compared))
    while not common and len(compared) > 1:  # drop the least-measured pair (never the stable one) until some overlap
        victim = min((k for k in compared if not is_stable(k)),
                     key=lambda k: (sum(r["episodes"] for r in k.sets.values()), -k.planner.version,
                                    -k.controller.version))
        compared.remove(victim)
        dropped.append(victim)
        common = set.intersection(*(set(k.sets) for k in compared))
    keys = sorted(common)

    def score(k: Candidate) -> float:
        s, n = k.pooled(keys)
        return s / n if n else 0.0

    best = sorted(compared, key=lambda k: (-score(k), not is_stable(k), k.planner.version, k.controller.version))[0]
    from hide.stats import wilson_interval

    def line(k: Candidate) -> str:
        s, n = k.pooled(keys)
        lo, hi = wilson_interval(s, n)
        tag = f" ({default})" if is_stable(k) else ""
        return f"{k.label}{tag}: {s}/{n} = {100 * s / n:.1f} % [95 % {100 * lo:.1f}–{100 * hi:.1f}]"

    default = "the stable versions" if planner_ref.bare and controller_ref.bare else "the versions given"
    names = sorted({k[0] for k in keys})
    lines = [f"picked {best.label} by the compatibility record ({RECORD}): the best recorded validation success for "
             f"{planner_ref.base} × {controller_ref.base} on {len(names)} set(s): {', '.join(names)}"]
    lines += [f"  {line(k)}" + ("  ← picked" if k is best else "") for k in compared]
    if not any(is_stable(k) for k in compared):
        lines.append(f"  {stable_p.ref} + {stable_c.ref} ({default}): no validation record for this adapter and H")
    lines += [f"  not compared (its sets do not overlap): {k.label}" for k in dropped]
    evidence = dict.fromkeys(str(k.sets[key]["source"]) for k in compared for key in keys)
    lines.append(f"  evidence: {', '.join(evidence)}")
    lines.append(f"  override with an explicit version, e.g. --planner {best.planner.ref} "
                 f"--controller {best.controller.ref}")
    records = [{"planner": str(k.planner.ref), "controller": str(k.controller.ref), "stable": is_stable(k),
                "successes": k.pooled(keys)[0], "episodes": k.pooled(keys)[1], "sources": k.sources}
               for k in compared]
    moved = (best.planner.ref, best.controller.ref) != (stable_p.ref, stable_c.ref)
    return Pick(best.planner.ref, best.controller.ref, lines, records + [
        {"planner": str(k.planner.ref), "controller": str(k.controller.ref), "not_compared": True} for k in dropped],
        moved)


def _set_record(rec: dict[str, Any]) -> dict[str, Any]:
    keep = ("episodes", "successes", "seed", "max_steps", "mean_steps_success")
    return {k: rec[k] for k in keep if rec.get(k) is not None}


def _layer_pair(registry: Store, resolved: list[dict[str, Any]]) -> tuple[Resolved, Resolved] | None:
    """The published planner and controller a result's ``resolved`` list names, each with the sha256 it was
    evaluated with; ``None`` if either is missing or is no longer that file."""
    found: dict[str, Resolved] = {}
    for rec in resolved:
        if rec.get("kind") in ("planner", "controller") and isinstance(rec.get("ref"), str):
            try:
                res = registry.resolve(rec["ref"], rec["kind"])
            except ArtifactError:
                return None
            if res.sha256 != rec.get("sha256"):
                return None
            found[rec["kind"]] = res
    return (found["planner"], found["controller"]) if set(found) == {"planner", "controller"} else None


def _entry(p: Resolved, c: Resolved, adapter: dict[str, Any] | None, horizon: Any, split: str, sets: dict[str, Any],
           source: str, command: Any, evaluated_as: str) -> dict[str, Any]:
    return {"planner": {"ref": str(p.ref), "sha256": p.sha256}, "controller": {"ref": str(c.ref), "sha256": c.sha256},
            "adapter": adapter if _adapter_key(adapter) != "none" else None, "horizon": horizon, "split": split,
            "sets": sets, "evaluated_as": evaluated_as, "source": source, "command": command}


def record_from_results(registry: Store, project: Any, files: list[Any] | None = None) -> dict[str, Any]:
    """Build the compatibility record from recorded result files under ``project`` (default: every
    ``results/**/*.json``) and the agents' manifests in ``registry``.

    Taken: ``hide report`` files (each member whose layers are published with the sha256 they were evaluated with;
    its adapter is rebuilt exactly as the report built it: the fields its spec names, the scale derived), ``hide
    eval --json`` files on a validation maze (``agents/data/validation/``), and each agent manifest's recorded
    sets. Members that are training runs (``run:``) or unpublished layers are left out. Identical measurements
    recorded twice are kept once."""
    from pathlib import Path
    from urllib.parse import parse_qsl

    root = Path(project)
    paths = sorted(Path(f) for f in files) if files is not None else sorted((root / "results").glob("**/*.json"))
    entries: list[dict[str, Any]] = []
    for path in paths:
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError):
            continue
        if not isinstance(data, dict):
            continue
        source = path.relative_to(root).as_posix() if path.is_relative_to(root) else str(path)
        if isinstance(data.get("rows"), list) and data.get("split") in ("validation", "test"):
            for row in data["rows"]:
                for member in (row.get("members") or []) if isinstance(row, dict) else []:
                    spec = str(member.get("spec", ""))
                    pair = _layer_pair(registry, member.get("resolved") or [])
                    if pair is None or spec.startswith("run:"):
                        continue
                    if spec.startswith("agent/"):
                        agent = next((r for r in member["resolved"] if r.get("kind") == "agent"), None)
                        try:
                            config = registry.resolve(agent["ref"], "agent").manifest.get("config") or {}
                        except (ArtifactError, TypeError, KeyError):
                            continue
                        adapter, horizon = config.get("adapter"), config.get("horizon")
                    else:
                        query = dict(parse_qsl(spec.partition("?")[2]))
                        comp = check_pair(registry, pair[0].ref, pair[1].ref, adapter="auto",
                                          reach=float(query.get("reach", 0.0)),
                                          clearance=float(query.get("clearance", 0.0)),
                                          margin=int(query.get("margin", 0)))
                        adapter, horizon = (comp.adapter.to_dict() if comp.adapter else None), comp.horizon
                    sets = {name: _set_record(r) for name, r in (member.get("results") or {}).items()
                            if isinstance(r, dict) and r.get("split", data["split"]) == data["split"]}
                    if sets:
                        entries.append(_entry(*pair, adapter, horizon, data["split"], sets, source,
                                              data.get("command"), spec))
        elif isinstance(data.get("resolved"), list) and isinstance(data.get("mazes"), str):
            mazes = Path(data["mazes"]).as_posix()
            if "agents/data/validation/" not in mazes or not isinstance(data.get("episodes"), int):
                continue
            pair = _layer_pair(registry, data["resolved"])
            if pair is None:
                continue
            name = mazes.split("agents/data/", 1)[1].removesuffix(".maze")
            entries.append(_entry(*pair, data.get("adapter"), data.get("horizon"), "validation",
                                  {name: _set_record(data)}, source, data.get("command"),
                                  str(data["resolved"][0].get("ref"))))
    for entry in registry.list("agent"):
        for version in entry.versions:
            agent = registry.resolve(Ref("agent", entry.name, version))
            m = agent.manifest
            pair = _layer_pair(registry, list((m.get("layers") or {}).values()))
            results = m.get("results") or {}
            if pair is None or not results.get("sets"):
                continue
            for split in ("validation", "test"):
                sets = {n: _set_record(r) for n, r in results["sets"].items()
                        if isinstance(r, dict) and ("validation" in n) == (split == "validation")}
                if sets:
                    base = next((Path(r) for r in getattr(registry, "roots", None) or [registry.root]
                                 if agent.path.is_relative_to(r)), agent.path.parents[2])
                    entries.append(_entry(*pair, (m.get("config") or {}).get("adapter"),
                                          (m.get("config") or {}).get("horizon"), split, sets,
                                          f"{base.name}/{agent.path.relative_to(base).as_posix()}/manifest.json",
                                          results.get("command"), str(agent.ref)))
    unique: dict[str, dict[str, Any]] = {}
    for e in entries:
        key = json.dumps([e["planner"], e["controller"], _adapter_key(e["adapter"]), e["horizon"], e["split"],
                          e["sets"]], sort_keys=True)
        unique.setdefault(key, e)
    return {"schema": RECORD_SCHEMA, "rule": PICK_RULE,
            "made_by": "hide.composer.record_from_results(the bundled registry, the project root): "
                       "python -c \"from hide.composer import write_record; write_record()\"",
            "entries": list(unique.values())}


def write_record(registry: Store | None = None, project: Any = None) -> Any:
    """(Re)write ``<registry root>/compatibility.json`` from the project's recorded results (atomically)."""
    import os
    from pathlib import Path

    from hide.store import default_root

    reg = registry if registry is not None else Store(default_root())
    proj = Path(project) if project is not None else Path(__file__).resolve().parent.parent
    record = record_from_results(reg, proj)
    path = Path(reg.root) / RECORD
    try:  # hand-written notes per reference (shown on the cards) are kept across rebuilds
        notes = json.loads(path.read_text(encoding="utf-8")).get("notes")
    except (OSError, ValueError, AttributeError):
        notes = None
    if isinstance(notes, dict) and notes:
        record["notes"] = notes
    tmp = path.with_name(f".{RECORD}.tmp")
    head = {k: v for k, v in record.items() if k != "entries"}
    body = ",\n".join("  " + json.dumps(e, sort_keys=True) for e in record["entries"])  # one entry a line
    tmp.write_text(json.dumps(head, indent=1)[:-2] + ',\n "entries": [\n' + body + "\n ]\n}\n", encoding="utf-8")
    os.replace(tmp, path)
    return path
