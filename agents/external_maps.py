"""Maps from outside: ROS ``map_server`` maps (YAML + PGM/PNG) and ``nav_msgs/OccupancyGrid`` JSON.

Both become an :class:`OccupancyMap`: occupancy values in the ``OccupancyGrid`` convention (0 free …
100 occupied, −1 unknown), **row 0 north** (our image convention; ``OccupancyGrid.data`` starts at the
south-west cell and is flipped on reading), ``resolution`` metres per cell and the map-frame position of
the south-west corner (``origin``). From there:

* :func:`planner_grid` — the planner's occupancy image (1 free, 0 wall) at the planner's metres per pixel
  and the :class:`~hide.agents.grid.GridFrame` to go with it, plus the map-frame point the grid frame is
  centred on (a pure function, for ``POST /v1/subgoal`` and ``hide plan``-style callers);
* :func:`map_layout` — a maze :class:`~hide.agents.maze.Layout` for ``hide eval`` (bodies are simulated in
  layouts): cells of ``cell_metres`` map metres, walls wherever a cell holds an obstacle.

ROS conventions (``map_server``): a pixel's occupancy probability is ``p = (max − v) / max`` (``negate: 0``)
or ``v / max`` (``negate: 1``); mode ``trinary`` (default): ``p > occupied_thresh`` → 100, ``p <
free_thresh`` → 0, otherwise −1 (unknown); mode ``scale``: the same ends, and between them
``99 · (p − free_thresh) / (occupied_thresh − free_thresh)``, and a transparent pixel is unknown; mode
``raw``: the pixel value itself. A cell counts as an obstacle when its value is ``≥ occupied_at``
(default 65, ``occupied_thresh`` 0.65 in percent); unknown cells are obstacles unless ``unknown="free"``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from hide.agents.grid import GridFrame
from hide.agents.maze import FREE, GOAL, START, WALL, Layout, MazeError, read_text_file, validate

UNKNOWN = -1
Unknown = Literal["wall", "free"]


@dataclass(frozen=True)
class OccupancyMap:
    """An occupancy map: ``values`` (H, W) int8 in 0..100 or −1, row 0 north; ``resolution`` m per cell;
    ``origin`` (x, y) of the south-west corner in the map frame (metres)."""

    values: np.ndarray
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)
    name: str = "map"

    @property
    def shape(self) -> tuple[int, int]:
        return int(self.values.shape[0]), int(self.values.shape[1])

    @property
    def centre(self) -> tuple[float, float]:
        """The map-frame point at the middle of the map."""
        h, w = self.shape
        return self.origin[0] + w * self.resolution / 2, self.origin[1] + h * self.resolution / 2

    def obstacles(self, occupied_at: int = 65, unknown: Unknown = "wall") -> np.ndarray:
        """(H, W) bool: True where a body may not go."""
        if unknown not in ("wall", "free"):
            raise ValueError(f"unknown must be 'wall' or 'free', got {unknown!r}")
        blocked = self.values >= occupied_at
        return blocked | (self.values == UNKNOWN) if unknown == "wall" else blocked


# --------------------------------------------------------------------------------------------------
# reading
# --------------------------------------------------------------------------------------------------
def _check_geometry(resolution: Any, origin: Any, source: str) -> tuple[float, tuple[float, float]]:
    try:
        res = float(resolution)
        ox, oy, *rest = (float(v) for v in origin)
    except (TypeError, ValueError):
        raise MazeError(f"resolution must be a number and origin [x, y(, yaw)], got {resolution!r}, {origin!r}",
                        source=source) from None
    if not (math.isfinite(res) and res > 0) or not all(math.isfinite(v) for v in (ox, oy, *rest)):
        raise MazeError(f"resolution must be > 0 and the origin finite, got {resolution!r}, {origin!r}",
                        source=source)
    if rest and abs(rest[0]) > 1e-9:
        raise MazeError(f"a rotated map origin (yaw {rest[0]:g} rad) is not supported; re-save the map with "
                        "yaw 0", source=source)
    return res, (ox, oy)


def read_pgm(data: bytes, source: str = "<pgm>") -> tuple[np.ndarray, int]:
    """A binary (P5) or ASCII (P2) PGM image as (H, W) uint16 and its ``maxval``; row 0 = top."""
    tokens: list[bytes] = []
    pos = 0
    while len(tokens) < 4:  # magic, width, height, maxval; '#' comments run to the end of the line
        while pos < len(data) and data[pos:pos + 1].isspace():
            pos += 1
        if data[pos:pos + 1] == b"#":
            end = data.find(b"\n", pos)
            pos = len(data) if end < 0 else end + 1
            continue
        start = pos
        while pos < len(data) and not data[pos:pos + 1].isspace() and data[pos:pos + 1] != b"#":
            pos += 1
        if start == pos:
            raise MazeError("truncated PGM header", source=source)
        tokens.append(data[start:pos])
    magic = tokens[0]
    if magic not in (b"P5", b"P2"):
        raise MazeError(f"not a PGM image (magic {magic[:2]!r}; expected P5 or P2)", source=source)
    try:
        width, height, maxval = (int(t) for t in tokens[1:])
    except ValueError:
        raise MazeError(f"bad PGM header {b' '.join(tokens)!r}", source=source) from None
    if not (0 < width <= 16384 and 0 < height <= 16384 and 0 < maxval < 65536):
        raise MazeError(f"PGM size {width}x{height} or maxval {maxval} out of range", source=source)
    if magic == b"P5":
        pos += 1  # exactly one whitespace byte after maxval
        dtype = np.dtype(">u2") if maxval > 255 else np.dtype(np.uint8)
        need = width * height * dtype.itemsize
        if len(data) - pos < need:
            raise MazeError(f"PGM pixel data truncated: {len(data) - pos} of {need} bytes", source=source)
        pixels = np.frombuffer(data, dtype=dtype, count=width * height, offset=pos).astype(np.uint16)
    else:
        values = data[pos:].split()
        if len(values) < width * height:
            raise MazeError(f"PGM pixel data truncated: {len(values)} of {width * height} values", source=source)
        if not all(v.isdigit() for v in values[:width * height]):
            raise MazeError("ASCII PGM pixel values must be whole numbers >= 0", source=source)
        pixels = np.array([int(v) for v in values[:width * height]], dtype=np.int64)
        if pixels.max(initial=0) > maxval:
            raise MazeError(f"PGM value above maxval {maxval}", source=source)
        pixels = pixels.astype(np.uint16)
    return pixels.reshape(height, width), maxval


def _read_image(path: Path) -> tuple[np.ndarray, int, np.ndarray | None]:
    """Grey pixels (H, W), their maxval and an alpha mask (True = transparent) if the image has one."""
    data = path.read_bytes()
    if data[:2] in (b"P5", b"P2"):
        pixels, maxval = read_pgm(data, str(path))
        return pixels, maxval, None
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - Pillow ships with matplotlib
        raise MazeError("only PGM maps can be read without Pillow", source=str(path)) from None
    try:
        with Image.open(path) as img:
            rgba = np.asarray(img.convert("RGBA"), dtype=np.uint16)
    except OSError as exc:
        raise MazeError(f"cannot read the map image: {exc}", source=str(path)) from None
    grey = rgba[..., :3].mean(axis=-1).round().astype(np.uint16)  # map_server averages the channels
    return grey, 255, rgba[..., 3] == 0


def read_ros_map(path: str | Path) -> OccupancyMap:
    """A ROS ``map_server`` map: the YAML file (its ``image`` is read relative to it)."""
    import yaml

    path = Path(path)
    source = str(path)
    try:
        meta = yaml.safe_load(read_text_file(path))
    except yaml.YAMLError as exc:
        raise MazeError(f"invalid YAML: {exc}", source=source) from None
    if not isinstance(meta, dict) or not {"image", "resolution", "origin"} <= set(meta):
        raise MazeError("a map_server YAML needs 'image', 'resolution' and 'origin'", source=source)
    resolution, origin = _check_geometry(meta["resolution"], meta["origin"], source)
    mode = str(meta.get("mode", "trinary"))
    if mode not in ("trinary", "scale", "raw"):
        raise MazeError(f"unknown mode {mode!r} (expected trinary, scale or raw)", source=source)
    negate = int(meta.get("negate", 0))
    occ_t, free_t = float(meta.get("occupied_thresh", 0.65)), float(meta.get("free_thresh", 0.196))
    if negate not in (0, 1) or not (0.0 <= free_t < occ_t <= 1.0):
        raise MazeError(f"need negate 0/1 and 0 <= free_thresh < occupied_thresh <= 1, got negate={negate}, "
                        f"free_thresh={free_t}, occupied_thresh={occ_t}", source=source)
    image = path.parent / str(meta["image"])
    if not image.is_file():
        raise MazeError(f"map image {image} not found", source=source)
    pixels, maxval, transparent = _read_image(image)
    values = ros_occupancy(pixels, maxval, mode=mode, negate=bool(negate), occupied_thresh=occ_t,
                           free_thresh=free_t, transparent=transparent)
    return OccupancyMap(values, resolution, origin, path.stem)


def ros_occupancy(pixels: np.ndarray, maxval: int, *, mode: str = "trinary", negate: bool = False,
                  occupied_thresh: float = 0.65, free_thresh: float = 0.196,
                  transparent: np.ndarray | None = None) -> np.ndarray:
    """Image pixels → ``OccupancyGrid`` values by ``map_server``'s rules (see the module docstring)."""
    v = pixels.astype(np.float64)
    if mode == "raw":
        out = np.where(v > 100, UNKNOWN, v).astype(np.int8)
        return out
    p = v / maxval if negate else (maxval - v) / maxval
    out = np.full(p.shape, UNKNOWN, dtype=np.int8)
    out[p > occupied_thresh] = 100
    out[p < free_thresh] = 0
    if mode == "scale":
        between = (p >= free_thresh) & (p <= occupied_thresh)
        out[between] = np.round(99 * (p[between] - free_thresh) / (occupied_thresh - free_thresh)).astype(np.int8)
        if transparent is not None:
            out[transparent] = UNKNOWN
    return out


def occupancy_grid_from_dict(msg: dict[str, Any], name: str = "map", source: str = "<OccupancyGrid>") -> OccupancyMap:
    """A ``nav_msgs/OccupancyGrid`` as JSON: ``{"info": {"resolution", "width", "height", "origin":
    {"position": {"x", "y"}, "orientation": {...}}}, "data": [...]}`` (``data`` row-major from the south-west
    cell), or the flat form ``{"resolution", "width", "height", "origin": [x, y, yaw], "data"}``."""
    if not isinstance(msg, dict) or "data" not in msg:
        raise MazeError("an OccupancyGrid needs 'data' (and 'info' or 'resolution'/'width'/'height')", source=source)
    info = msg.get("info", msg)
    if not isinstance(info, dict):
        raise MazeError("'info' must be an object", source=source)
    origin: Any = info.get("origin", [0.0, 0.0])
    if isinstance(origin, dict):  # geometry_msgs/Pose
        pos, q = origin.get("position", {}), origin.get("orientation", {"w": 1.0})
        try:
            yaw = 2 * math.atan2(float(q.get("z", 0.0)), float(q.get("w", 1.0)))
            origin = [float(pos.get("x", 0.0)), float(pos.get("y", 0.0)), yaw]
        except (TypeError, ValueError, AttributeError):
            raise MazeError(f"bad origin pose {origin!r}", source=source) from None
    resolution, xy = _check_geometry(info.get("resolution"), origin, source)
    try:
        width, height = int(info["width"]), int(info["height"])
    except (KeyError, TypeError, ValueError):
        raise MazeError("'width' and 'height' must be whole numbers", source=source) from None
    data = msg["data"]
    if not (0 < width <= 16384 and 0 < height <= 16384):
        raise MazeError(f"size {width}x{height} out of range", source=source)
    if not isinstance(data, list) or len(data) != width * height:
        raise MazeError(f"'data' must be a list of width*height = {width * height} values, got "
                        f"{len(data) if isinstance(data, list) else type(data).__name__}", source=source)
    if not all(isinstance(v, int) and not isinstance(v, bool) and -1 <= v <= 100 for v in data):
        bad = next(v for v in data if not (isinstance(v, int) and not isinstance(v, bool) and -1 <= v <= 100))
        raise MazeError(f"'data' values must be integers in -1..100, got {bad!r}", source=source)
    values = np.asarray(data, dtype=np.int8).reshape(height, width)[::-1].copy()  # south row first → north first
    return OccupancyMap(values, resolution, xy, name)


def read_occupancy_grid_json(path: str | Path) -> OccupancyMap:
    path = Path(path)
    try:
        msg = json.loads(read_text_file(path))
    except json.JSONDecodeError as exc:
        raise MazeError(f"invalid JSON: {exc.msg}", source=str(path), line=exc.lineno, column=exc.colno) from None
    return occupancy_grid_from_dict(msg, path.stem, str(path))


def is_occupancy_grid(data: Any) -> bool:
    """Whether parsed JSON looks like an OccupancyGrid (rather than a Gymnasium-Robotics ``maze_map``)."""
    return isinstance(data, dict) and "data" in data and ("info" in data or "resolution" in data)


# --------------------------------------------------------------------------------------------------
# planner input
# --------------------------------------------------------------------------------------------------
def _block_any(mask: np.ndarray, k: int) -> np.ndarray:
    """(H, W) bool → (ceil(H/k), ceil(W/k)): True where any cell of the k×k block is; the ragged
    south/east edge is padded with True (outside the map is not known to be free)."""
    h, w = mask.shape
    ph, pw = -h % k, -w % k
    padded = np.pad(mask, ((0, ph), (0, pw)), constant_values=True)
    return padded.reshape(padded.shape[0] // k, k, padded.shape[1] // k, k).any(axis=(1, 3))


@dataclass(frozen=True)
class PlannerGrid:
    """The planner's view of a map: ``occupancy`` (1 free, 0 wall, row 0 north), its ``frame`` (planner world,
    origin at the grid centre), ``centre`` (the map-frame point of the grid centre) and ``scale`` (planner
    metres per map metre): ``planner_xy = scale · (map_xy − centre)``."""

    occupancy: np.ndarray
    frame: GridFrame
    centre: tuple[float, float]
    scale: float = 1.0

    def to_grid(self, map_xy: Sequence[float]) -> np.ndarray:
        """Map-frame xy → the planner world of :attr:`frame`."""
        return (np.asarray(map_xy, dtype=np.float64) - np.asarray(self.centre)) * self.scale

    def to_map(self, grid_xy: Sequence[float]) -> np.ndarray:
        """Planner-world xy (e.g. ``PlanResult.absolute``) → map-frame xy."""
        return np.asarray(grid_xy, dtype=np.float64) / self.scale + np.asarray(self.centre)


def planner_grid(occmap: OccupancyMap, metres_per_pixel: float, *, map_metres_per_pixel: float | None = None,
                 occupied_at: int = 65, unknown: Unknown = "wall", max_side: int = 1024) -> PlannerGrid:
    """The planner's occupancy image of ``occmap``, for a planner that reads ``metres_per_pixel`` (its
    ``GridSpec.metres_per_pixel``).

    Each planner pixel covers ``map_metres_per_pixel`` map metres (default: the same ``metres_per_pixel``,
    i.e. no change of scale; a smaller value shows the planner a 1 m corridor as wide as its own training
    corridors, an explicit scale recorded in :attr:`PlannerGrid.scale`), i.e. ``k`` map cells per side, and is
    a wall if any of them is an obstacle. ``k`` must be a whole number (±1 %); ``max_side`` bounds the cost
    (:class:`MazeError` beyond it).
    """
    map_mpp = float(metres_per_pixel if map_metres_per_pixel is None else map_metres_per_pixel)
    if not (math.isfinite(map_mpp) and map_mpp > 0 and math.isfinite(metres_per_pixel) and metres_per_pixel > 0):
        raise MazeError(f"metres per pixel must be > 0, got {metres_per_pixel!r}, {map_metres_per_pixel!r}",
                        source=occmap.name)
    k = map_mpp / occmap.resolution
    kk = round(k)
    if kk < 1 or abs(k - kk) > 0.01 * kk:
        raise MazeError(f"{map_mpp:g} map metres per planner pixel is not a whole number of the map's "
                        f"{occmap.resolution:g} m cells; resample the map or choose another scale", source=occmap.name)
    h, w = -(-occmap.shape[0] // kk), -(-occmap.shape[1] // kk)
    if max(h, w) > max_side:
        raise MazeError(f"the map is {h}x{w} planner pixels; at most {max_side} per side", source=occmap.name)
    grid = ~_block_any(occmap.obstacles(occupied_at, unknown), kk)
    # The block grid starts at the map's north-west corner; its centre is the map-frame point below.
    ox, oy = occmap.origin
    top = oy + occmap.shape[0] * occmap.resolution
    centre = (ox + w * kk * occmap.resolution / 2, top - h * kk * occmap.resolution / 2)
    return PlannerGrid(grid.astype(np.float32), GridFrame(h, w, float(metres_per_pixel)), centre,
                       float(metres_per_pixel) / (kk * occmap.resolution))


# --------------------------------------------------------------------------------------------------
# layouts for hide eval
# --------------------------------------------------------------------------------------------------
def _farthest(free: np.ndarray, source: tuple[int, int]) -> tuple[tuple[int, int], dict[tuple[int, int], int]]:
    from collections import deque

    dist = {source: 0}
    queue = deque([source])
    far = source
    while queue:
        i, j = queue.popleft()
        if dist[(i, j)] > dist[far]:
            far = (i, j)
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            n = (i + di, j + dj)
            if 0 <= n[0] < free.shape[0] and 0 <= n[1] < free.shape[1] and free[n] and n not in dist:
                dist[n] = dist[(i, j)] + 1
                queue.append(n)
    return far, dist


def map_layout(occmap: OccupancyMap, cell_metres: float = 1.0, *, start: Sequence[float] | None = None,
               goal: Sequence[float] | None = None, occupied_at: int = 65, unknown: Unknown = "wall",
               max_side: int = 128) -> Layout:
    """A maze layout of ``occmap``: cells of ``cell_metres`` map metres (a wall if any map cell in it is an
    obstacle) inside a ring of walls. ``start``/``goal`` are map-frame xy; without them the start and goal
    are the two free cells farthest apart by path (in the region where that path is longest)."""
    k = cell_metres / occmap.resolution
    kk = round(k)
    if kk < 1 or abs(k - kk) > 0.01 * kk:
        raise MazeError(f"cell_metres {cell_metres:g} must be a whole number of the map's {occmap.resolution:g} m "
                        "cells", source=occmap.name)
    free = ~_block_any(occmap.obstacles(occupied_at, unknown), kk)
    free = np.pad(free, 1, constant_values=False)
    if max(free.shape) > max_side:
        raise MazeError(f"the layout would be {free.shape[0]}x{free.shape[1]} cells; at most {max_side} per side "
                        "(use larger cells)", source=occmap.name)
    top = occmap.origin[1] + occmap.shape[0] * occmap.resolution

    def cell_of(xy: Sequence[float], what: str) -> tuple[int, int]:
        x, y = (float(v) for v in xy)
        cell = (int((top - y) // cell_metres) + 1, int((x - occmap.origin[0]) // cell_metres) + 1)
        if not (0 <= cell[0] < free.shape[0] and 0 <= cell[1] < free.shape[1]) or not free[cell]:
            raise MazeError(f"{what} {list(xy)} is not on a free cell of the map", source=occmap.name)
        return cell

    if start is not None and goal is not None:
        s, g = cell_of(start, "start"), cell_of(goal, "goal")
    else:
        cells = list(zip(*np.nonzero(free), strict=True))
        if len(cells) < 2:
            raise MazeError("the map has fewer than two free cells at this cell size", source=occmap.name)
        seen: set[tuple[int, int]] = set()
        best: tuple[int, tuple[int, int], tuple[int, int]] = (-1, cells[0], cells[0])
        for c in cells:  # per connected region: a double BFS finds (nearly) its two farthest cells
            c = (int(c[0]), int(c[1]))
            if c in seen:
                continue
            a, region = _farthest(free, c)
            seen.update(region)
            b, dist = _farthest(free, a)
            if dist[b] > best[0]:
                best = (dist[b], a, b)
        _, s, g = best
        if s == g:
            raise MazeError("no two connected free cells", source=occmap.name)
    rows = [[FREE if f else WALL for f in row] for row in free]
    rows[s[0]][s[1]], rows[g[0]][g[1]] = START, GOAL
    return validate(Layout(tuple("".join(r) for r in rows), occmap.name), source=occmap.name)


def read_map_layouts(path: str | Path, cell_metres: float = 1.0) -> list[Layout]:
    """``hide eval``'s reader for outside maps: a ``map_server`` YAML or an OccupancyGrid JSON → one layout."""
    path = Path(path)
    occmap = read_ros_map(path) if path.suffix.lower() in (".yaml", ".yml") else read_occupancy_grid_json(path)
    return [map_layout(occmap, cell_metres)]
