"""Hindsight goal relabelling for a goal-conditioned controller (HER's "future" and "final" goals).

One controller attempt toward one relative subgoal is a *segment*: observations ``obs[0..n]``,
achieved positions ``xy[0..n]`` (world xy of the body, or of the cube for the arm) and the ``n``
actions between them. :func:`add_hindsight_segment` stores the ``n`` transitions three times — for
the goal that was asked for, for a goal achieved later in the segment ("future"), and for where
the segment ended ("final") — with the sparse reward ``0`` (and ``done``) when the next position is
within ``threshold`` (L∞) of the goal, else ``−1``. Goals are relative (``target − xy``), or the target
itself for a controller of absolute goals (``goal_frame="absolute"``, whose observation then holds its
position: :attr:`~hide.controllers.configs.ControllerConfig.observes_position`).
"""

from __future__ import annotations

import numpy as np

from hide.controllers.replay import ReplayBuffer

CONTROLLER_FIELDS = ("obs", "goal", "action", "reward", "next_obs", "next_goal", "done")


def controller_replay(obs_dim: int, action_dim: int, capacity: int, goal_dim: int = 2) -> ReplayBuffer:
    """An empty buffer with the fields :func:`add_hindsight_segment` writes and DDPG reads."""
    return ReplayBuffer({"obs": (obs_dim,), "goal": (goal_dim,), "action": (action_dim,), "reward": (),
                         "next_obs": (obs_dim,), "next_goal": (goal_dim,), "done": ()}, capacity)


def add_hindsight_segment(replay: ReplayBuffer, obs: np.ndarray, xy: np.ndarray, actions: np.ndarray,
                          subgoal: np.ndarray, threshold: float, rng: np.random.Generator,
                          fell: float | None = None, goal_frame: str = "relative") -> int:
    """Store one segment with its asked-for, future and final goals; returns the transitions added.

    ``fell`` (a penalty, e.g. H): the segment's last step put the body where it cannot go on from (the
    ant on its back). That step is stored, for every goal, as reward ``−fell`` and ``done`` — never as a
    goal reached — and the hindsight goals come only from positions before it.
    """
    if goal_frame not in ("relative", "absolute"):
        raise ValueError(f"goal_frame must be 'relative' or 'absolute', got {goal_frame!r}")
    n = len(actions)
    if n == 0:
        return 0
    if len(obs) != n + 1 or len(xy) != n + 1:
        raise ValueError(f"a segment of {n} actions needs {n + 1} observations and positions, got "
                         f"{len(obs)} and {len(xy)}")
    last = n if fell is None else n - 1  # the last position a hindsight goal may come from
    targets = [np.repeat(np.asarray(subgoal, dtype=np.float64)[None], n, axis=0)]
    if last >= 1:
        future = np.minimum(rng.integers(np.arange(n), n) + 1, last)  # achieved after a step k..n-1
        targets.append(xy[future])
    if last > 1:
        targets.append(np.repeat(xy[last][None], n, axis=0))
    for target in targets:
        if goal_frame == "absolute":
            goal = next_goal = target.astype(np.float32)
            hit = np.max(np.abs(target - xy[1:]), axis=1) <= threshold
        else:
            goal = (target - xy[:-1]).astype(np.float32)
            next_goal = (target - xy[1:]).astype(np.float32)
            hit = np.max(np.abs(next_goal), axis=1) <= threshold
        reward = np.where(hit, 0.0, -1.0).astype(np.float32)
        done = hit.astype(np.float32)
        if fell is not None:
            reward[-1], done[-1] = -float(fell), 1.0
        replay.add_batch(obs=obs[:-1], goal=goal, action=actions, reward=reward, next_obs=obs[1:],
                         next_goal=next_goal, done=done)
    return n * len(targets)
