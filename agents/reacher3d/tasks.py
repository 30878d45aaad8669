"""Reacher tasks: a seeded obstacle set, a start configuration and a target pose; the bundled task files.

A task's target is a **configuration** ``q*``; the targets Fig. 4c draws (elbow and tip, green and yellow) are
its forward kinematics. Generation (:func:`generate_tasks`), all from one seed:

1. an obstacle set: 3–5 axis-aligned boxes (half sizes 0.08–0.2 m) around the arm, centres 0.35–0.95 m from
   the base axis, 0.1–1.3 m high;
2. its joint-space grid (:func:`hide.agents.reacher3d.cspace.occupancy_grid`) and the largest 26-connected free
   region (the 3-D shortest-path planner's graph, no corner cutting);
3. ``per_set`` (start, target) pairs in that region, at least ``min_separation`` voxels apart along some axis
   (so a task takes several subgoals), each at a random point of its voxel (not the centre) that is itself
   collision-free; every second task of a set (``t1``, ``t3``, …) is one where the arm, moved along the straight
   joint-space segment from start to target, touches something (MuJoCo, 41 configurations) — so at least 40 %
   of the tasks need a planner that goes around.

Files (``agents/data/reacher3d.json`` and ``agents/data/validation/reacher3d.json``) are JSON with a ``header``
(the command that wrote them, the seed, the generator version), the ``obstacle_sets`` (each once) and the
``tasks`` (one per line, naming their set by index); :func:`load_tasks` validates every field.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hide.agents.bodies.reacher3 import GRID_SHAPE, JOINT_HIGH, JOINT_LOW, Obstacle, forward_kinematics

GENERATOR = "hide.reacher3d.tasks/3"
DATA = Path(__file__).resolve().parents[1] / "data"
TEST_FILE = DATA / "reacher3d.json"
VALIDATION_FILE = DATA / "validation" / "reacher3d.json"
TEST_SEED, VALIDATION_SEED = 24_000, 24_500
"""The seeds of the bundled test and validation sets (the validation twin: same generator, other seed)."""


@dataclass(frozen=True)
class ReacherTask:
    """One task: obstacles, start configuration, target configuration (rad)."""

    name: str
    obstacles: tuple[Obstacle, ...]
    start: tuple[float, float, float]
    target: tuple[float, float, float]

    @property
    def elbow_target(self) -> np.ndarray:
        return forward_kinematics(np.asarray(self.target))[0]

    @property
    def tip_target(self) -> np.ndarray:
        return forward_kinematics(np.asarray(self.target))[1]

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "obstacles": [o.to_dict() for o in self.obstacles],
                "start": [round(v, 5) for v in self.start], "target": [round(v, 5) for v in self.target]}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ReacherTask:
        try:
            start, target = tuple(float(v) for v in data["start"]), tuple(float(v) for v in data["target"])
            obstacles = tuple(Obstacle.from_dict(o) for o in data["obstacles"])
            name = str(data["name"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"a task needs name, obstacles, start and target: {exc!r}") from exc
        for what, q in (("start", start), ("target", target)):
            if len(q) != 3 or not all(math.isfinite(v) and lo <= v <= hi
                                      for v, lo, hi in zip(q, JOINT_LOW, JOINT_HIGH, strict=True)):
                raise ValueError(f"task {name}: {what} {list(q)} is not 3 angles within the joint ranges")
        return cls(name, obstacles, start, target)  # type: ignore[arg-type]


def random_obstacles(rng: np.random.Generator) -> tuple[Obstacle, ...]:
    """3–5 boxes around the arm (see the module docstring)."""
    out = []
    for _ in range(int(rng.integers(3, 6))):
        radius, angle = rng.uniform(0.35, 0.95), rng.uniform(-math.pi, math.pi)
        centre = (radius * math.cos(angle), radius * math.sin(angle), rng.uniform(0.1, 1.3))
        out.append(Obstacle(tuple(round(v, 4) for v in centre),  # type: ignore[arg-type]
                            tuple(round(float(v), 4) for v in rng.uniform(0.08, 0.2, 3))))  # type: ignore[arg-type]
    return tuple(out)


def largest_component(free: np.ndarray) -> np.ndarray:
    """Boolean mask of the largest region of ``free`` connected by the 3-D shortest-path planner's steps."""
    from scipy.sparse.csgraph import connected_components

    from hide.planners.classical3d import voxel_graph

    graph = voxel_graph(free)
    _, labels = connected_components(graph, directed=False)
    labels = labels.reshape(free.shape)
    counts = np.bincount(labels[free], minlength=labels.max() + 1)
    return free & (labels == int(np.argmax(counts)))


def generate_tasks(n: int, seed: int, *, per_set: int = 5, min_separation: int = 4,
                   progress: Any = None) -> list[ReacherTask]:
    """``n`` tasks from ``seed`` (see the module docstring); ``progress(done, n)`` after each obstacle set."""
    from hide.agents.reacher3d.cspace import CollisionChecker, joint_frame, occupancy_grid

    rng = np.random.default_rng(seed)
    frame = joint_frame(GRID_SHAPE)
    tasks: list[ReacherTask] = []
    set_index = 0
    while len(tasks) < n:
        obstacles = random_obstacles(rng)
        region = largest_component(occupancy_grid(obstacles) > 0.5)
        cells = np.argwhere(region)
        checker = CollisionChecker(obstacles, margin=0.0)
        made, tries = 0, 0
        while made < per_set and len(tasks) < n and tries < 200:
            tries += 1
            a, b = cells[rng.integers(len(cells))], cells[rng.integers(len(cells))]
            if np.abs(a - b).max() < min_separation:
                continue
            start, target = (frame.from_voxel(v + rng.uniform(0.2, 0.8, 3)) for v in (a, b))
            if checker.collides(np.stack([start, target])).any():
                continue
            if made % 2:  # odd tasks: the arm moving along the straight joint-space segment must hit something
                line = start + np.linspace(0.0, 1.0, 41)[:, None] * (target - start)
                if not checker.collides(line).any():
                    continue
            tasks.append(ReacherTask(f"s{seed}-o{set_index}-t{made}", obstacles,
                                     tuple(float(v) for v in start), tuple(float(v) for v in target)))  # type: ignore[arg-type]
            made += 1
        set_index += 1
        if progress is not None:
            progress(len(tasks), n)
    return tasks


def save_tasks(path: Path, tasks: list[ReacherTask], header: dict[str, Any]) -> None:
    """Write a task file atomically: each obstacle set once (``obstacle_sets``), then one task per line
    naming its set by index."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    sets: dict[tuple[Obstacle, ...], int] = {}
    for t in tasks:
        sets.setdefault(t.obstacles, len(sets))
    compact = (",", ":")
    lines = ['{"header": ' + json.dumps({"generator": GENERATOR, **header}, separators=compact) + ",",
             ' "obstacle_sets": [',
             ",\n".join("  " + json.dumps([o.to_dict() for o in obs], separators=compact) for obs in sets) + "],",
             ' "tasks": [',
             ",\n".join("  " + json.dumps({**t.to_dict(), "obstacles": sets[t.obstacles]}, separators=compact)
                        for t in tasks) + "]}"]
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text("\n".join(lines) + "\n")
    tmp.replace(path)


def load_tasks(path: str | Path) -> list[ReacherTask]:
    """The tasks of a task file; ``ValueError`` naming the file and the problem otherwise."""
    path = Path(path)
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: not a readable task file ({exc})") from exc
    if not isinstance(data, dict) or not isinstance(data.get("tasks"), list) or not data["tasks"]:
        raise ValueError(f"{path}: expected a JSON object with a non-empty 'tasks' list")
    gen = (data.get("header") or {}).get("generator")
    if gen != GENERATOR:
        raise ValueError(f"{path}: generator {gen!r}, this hide reads {GENERATOR!r}")
    sets = data.get("obstacle_sets")
    if not isinstance(sets, list):
        raise ValueError(f"{path}: expected an 'obstacle_sets' list")
    out = []
    for i, t in enumerate(data["tasks"]):
        try:
            index = t["obstacles"]
            if isinstance(index, bool) or not isinstance(index, int) or not 0 <= index < len(sets):
                raise ValueError(f"task {i}: obstacles must index obstacle_sets (0..{len(sets) - 1}), got {index!r}")
            out.append(ReacherTask.from_dict({**t, "obstacles": sets[index]}))
        except (ValueError, TypeError, KeyError) as exc:
            raise ValueError(f"{path}: {exc}") from exc
    return out


def main(argv: list[str] | None = None) -> None:
    """``python -m hide.agents.reacher3d.tasks [--split test|validation] [--n 500]``: write a bundled task file."""
    import argparse
    import sys

    ap = argparse.ArgumentParser(description="write the reacher's bundled task files")
    ap.add_argument("--split", choices=("test", "validation"), default="test")
    ap.add_argument("--n", type=int, default=500)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    seed = TEST_SEED if args.split == "test" else VALIDATION_SEED
    out = args.out or (TEST_FILE if args.split == "test" else VALIDATION_FILE)

    def progress(done: int, total: int) -> None:
        print(f"\r{done}/{total} tasks", end="", file=sys.stderr, flush=True)

    tasks = generate_tasks(args.n, seed, progress=progress)
    print(file=sys.stderr)
    command = f"python -m hide.agents.reacher3d.tasks --split {args.split} --n {args.n}"
    save_tasks(out, tasks, {"command": command, "seed": seed, "n": len(tasks), "per_set": 5,
                            "grid_shape": list(GRID_SHAPE)})
    print(f"wrote {len(tasks)} tasks to {out}")


if __name__ == "__main__":
    main()
