"""The one training loop every trainer runs, with hooks for the parts that differ.

:class:`TrainingLoop` owns what HAC (:mod:`hide.training.hac`) and the arm's push trainer
(:mod:`hide.training.push_training`) share: the episode loop and its budget, the pause
(``stop_after_s``, ``until_episode``), evaluation and checkpoint timing, the progress line with ETA,
``progress.csv`` and TensorBoard logs, the resumable checkpoint and a clean stop on Ctrl-C / SIGTERM
(checkpoint written, then the loop returns with :attr:`TrainingLoop.interrupted` set). A trainer
implements the hooks:

* :meth:`~TrainingLoop.train_episode` — one training episode and its updates (advances the counters);
* :meth:`~TrainingLoop.evaluate` — the columns of one ``progress.csv`` row (greedy evaluation);
* :meth:`~TrainingLoop.checkpoint_parts` / :meth:`~TrainingLoop.restore_parts` — its tensors;
* optionally :meth:`~TrainingLoop.before_training`, :meth:`~TrainingLoop.budget_left`,
  :meth:`~TrainingLoop.after_resume`.

The config needs ``episodes``, ``eval_every``, ``checkpoint_every_s``, ``to_dict()``/``from_dict()``; the
counters ``episode``, ``env_steps``, ``wall_clock_s`` and ``history``.

:class:`JointTrainingLoop` is the loop of every trainer that learns a planner and a controller together (HiDe
and its ablations, HAC, HIRO, the reacher): it implements those hooks from three of its own —
:meth:`~JointTrainingLoop.run_episode`, :meth:`~JointTrainingLoop.update` and
:meth:`~JointTrainingLoop.greedy_eval` — plus the env-step budget, the target bookkeeping and the two
learners' and buffers' checkpoint.
"""

from __future__ import annotations

import importlib.util
import math
import signal
import threading
import time
from abc import ABC, abstractmethod
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any, ClassVar

import numpy as np
import torch

from hide.training.checkpoint import (
    check_same_config,
    load_checkpoint,
    prefixed,
    save_checkpoint,
    write_progress,
)
from hide.training.export import keep_snapshot
from hide.training.progress import ProgressLine, eta_seconds

ROLLING = 50
"""Training metrics in the progress line and ``progress.csv`` are means over this many recent episodes."""


@dataclass
class EpisodeReport:
    """What one :meth:`TrainingLoop.train_episode` returns."""

    steps: int
    """Primitive environment steps of the episode."""
    rolling: dict[str, float] = field(default_factory=dict)
    """Metrics averaged over the last :data:`ROLLING` episodes that reported them (e.g. ``success``)."""
    losses: dict[str, float] = field(default_factory=dict)
    """The last update's statistics (logged with the next evaluation)."""
    note: str = ""
    """A short word for the progress line (e.g. the arm's ``demo`` / ``explore`` phase)."""


class TensorBoardLog:
    """Scalars of each ``progress.csv`` row as TensorBoard events in ``<run_dir>/tensorboard/`` — when the
    ``tensorboard`` package is installed (``pip install 'hide[tensorboard]'``); otherwise nothing."""

    def __init__(self, run_dir: Path) -> None:
        self.dir = Path(run_dir) / "tensorboard"
        self.available = importlib.util.find_spec("tensorboard") is not None
        self._writer: Any = None

    def add_row(self, row: dict[str, Any]) -> None:
        if not self.available:
            return
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(self.dir))
        step = int(row["episode"])
        for key, value in row.items():
            if key != "episode" and isinstance(value, int | float) and math.isfinite(value):
                self._writer.add_scalar(key, value, global_step=step)
        self._writer.flush()

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._writer = None


class StopOnSignal:
    """Within this context the first Ctrl-C (SIGINT) or SIGTERM only asks the loop to stop at the end of the
    current episode (:attr:`signum`); a second Ctrl-C interrupts at once. Outside the main thread it
    installs nothing."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self, announce: Any = print) -> None:
        self.signum: int | None = None
        self._announce = announce
        self._previous: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum
        self._announce(f"{signal.Signals(signum).name}: stopping after this episode, writing a checkpoint "
                       "(Ctrl-C again to quit without one)")

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)
        self._previous.clear()


class TrainingLoop(ABC):
    """The shared loop; subclasses set ``config``, ``counters``, ``rng`` and implement the hooks."""

    CHECKPOINT_VERSION: ClassVar[int] = 1
    CHECKPOINT_AT_EVALUATION: ClassVar[bool] = True
    """Checkpoint at every evaluation as well as on the wall clock (``checkpoint_every_s``) and at every stop; a
    trainer that evaluates often and checkpoints a large state sets it ``False``."""
    config: Any
    counters: Any
    rng: np.random.Generator

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.interrupted: int | None = None
        """The signal number that stopped the last :meth:`train` (``None``: it ran to its end or pause)."""
        self.tensorboard = TensorBoardLog(self.run_dir)
        self.keep_snapshots = False
        """Export the layers at every evaluation to ``<run_dir>/kept/episode-N/`` (``--keep-snapshots``)."""
        self._last_checkpoint = time.perf_counter()

    # --- hooks --------------------------------------------------------------------------------
    @property
    @abstractmethod
    def title(self) -> str:
        """Short name of the run for the progress line (e.g. ``ball/complex s0``)."""

    @abstractmethod
    def train_episode(self) -> EpisodeReport:
        """Run one training episode and its updates; advance ``counters.episode`` and ``env_steps``."""

    @abstractmethod
    def evaluate(self, losses: dict[str, float], rolling: dict[str, float]) -> dict[str, Any]:
        """The trainer's columns of a ``progress.csv`` row (after ``episode``, ``env_steps``,
        ``wall_clock_s``), given the last losses and the rolling training metrics."""

    @abstractmethod
    def checkpoint_parts(self) -> dict[str, dict[str, torch.Tensor]]:
        """``{prefix: tensors}`` to checkpoint (learners, buffers)."""

    @abstractmethod
    def restore_parts(self, parts: dict[str, torch.Tensor]) -> None:
        """Load what :meth:`checkpoint_parts` wrote (``prefixed(parts, prefix)`` gives one part)."""

    def before_training(self) -> None:
        """Called once at the start of every :meth:`train`."""
        return None

    def budget_left(self) -> bool:
        """Whether the run may go on besides the episode budget (e.g. an env-step budget)."""
        return True

    def after_resume(self, saved_config: Any) -> None:
        """Called after a checkpoint was loaded (``saved_config``: the config it was made with)."""
        return None

    def progress_metrics(self, report: EpisodeReport, rolling: dict[str, float]) -> list[str]:
        """The progress line's metrics, most important first (dropped from the end on narrow terminals)."""
        out = [f"{self.counters.env_steps:,} steps"]
        if report.note:
            out.append(report.note)
        return out + [f"{name} {value:.0%}" for name, value in rolling.items() if math.isfinite(value)]

    # --- the loop -----------------------------------------------------------------------------
    def train(self, progress: bool = True, stop_after_s: float | None = None,
              until_episode: int | None = None) -> Any:
        """Train until the episode budget (or :meth:`budget_left`) is spent, or pause — checkpointed,
        resumable — once ``stop_after_s`` of wall-clock passed, the run reached episode ``until_episode``,
        or on Ctrl-C / SIGTERM (then :attr:`interrupted` holds the signal). Returns the counters."""
        c, k = self.config, self.counters
        started, wall0, episode0 = time.perf_counter(), k.wall_clock_s, k.episode
        windows: dict[str, deque[float]] = {}
        stop_at = min(c.episodes, until_episode or c.episodes)
        line = ProgressLine(self.title, enabled=progress)
        self.interrupted = None
        self.run_dir.mkdir(parents=True, exist_ok=True)  # not before: a run that fails to start leaves nothing
        self.before_training()
        if progress and not self.tensorboard.available:
            line.message("note: tensorboard is not installed, logging progress.csv only "
                         "(pip install 'hide[tensorboard]' for TensorBoard logs)")
        try:
            with StopOnSignal(announce=line.message) as stop:
                while k.episode < stop_at and self.budget_left():
                    report = self.train_episode()
                    k.wall_clock_s = wall0 + time.perf_counter() - started
                    for name, value in report.rolling.items():
                        windows.setdefault(name, deque(maxlen=ROLLING)).append(value)
                    rolling = {name: float(np.mean(w)) if w else float("nan") for name, w in windows.items()}
                    eta = eta_seconds(k.episode - episode0, time.perf_counter() - started, stop_at - k.episode)
                    line.update(k.episode, c.episodes, k.wall_clock_s, eta, self.progress_metrics(report, rolling))
                    if k.episode % c.eval_every == 0 or k.episode >= c.episodes or not self.budget_left():
                        self._log(report.losses, rolling)
                        if self.keep_snapshots:
                            keep_snapshot(self)
                        if self.CHECKPOINT_AT_EVALUATION:
                            self.save_checkpoint()
                        line.update(k.episode, c.episodes, k.wall_clock_s, eta,
                                    self.progress_metrics(report, rolling), force=True)
                    if time.perf_counter() - self._last_checkpoint >= c.checkpoint_every_s:
                        self.save_checkpoint()
                    if stop.signum is not None:
                        self.interrupted = stop.signum
                        break
                    if stop_after_s is not None and time.perf_counter() - started >= stop_after_s:
                        break
                self.save_checkpoint()
        finally:
            line.close()
            self.tensorboard.close()
        return k

    def _log(self, losses: dict[str, float], rolling: dict[str, float]) -> None:
        k = self.counters
        row = {"episode": k.episode, "env_steps": k.env_steps, "wall_clock_s": round(k.wall_clock_s, 2),
               **self.evaluate(losses, rolling)}
        k.history.append(row)
        write_progress(self.run_dir, k.history)
        self.tensorboard.add_row(row)

    # --- checkpoints ----------------------------------------------------------------------------
    def save_checkpoint(self) -> None:
        """Write everything needed to resume, atomically (:mod:`hide.training.checkpoint`)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        tensors: dict[str, torch.Tensor] = {}
        for prefix, part in self.checkpoint_parts().items():
            tensors.update({f"{prefix}/{key}": t for key, t in part.items()})
        tensors["rng/torch"] = torch.get_rng_state()
        save_checkpoint(self.run_dir, f"{self.counters.episode:08d}", tensors, {
            "version": self.CHECKPOINT_VERSION, "config": self.config.to_dict(), "counters": asdict(self.counters),
            "numpy_rng": self.rng.bit_generator.state})
        self._last_checkpoint = time.perf_counter()

    def load_checkpoint(self) -> bool:
        """Resume from ``checkpoint.json`` if present; refuse one made with a different config."""
        found = load_checkpoint(self.run_dir, self.CHECKPOINT_VERSION)
        if found is None:
            return False
        state, tensors = found
        saved = type(self.config).from_dict(state["config"])
        check_same_config(saved, self.config, self.run_dir)
        self.restore_parts(tensors)
        torch.set_rng_state(tensors["rng/torch"])
        self.rng.bit_generator.state = state["numpy_rng"]
        self.counters = type(self.counters)(**state["counters"])
        self.after_resume(saved)
        return True


__all__ = ["EpisodeReport", "JointTrainingLoop", "StopOnSignal", "TensorBoardLog", "TrainingLoop", "prefixed"]


class JointTrainingLoop(TrainingLoop):
    """A loop that trains a planner and a controller together (HiDe, HAC, HIRO, the reacher): one episode of
    both layers then their updates, a greedy evaluation of the pair, and their two learners and two replay
    buffers are what it checkpoints.

    Subclasses set ``planner_learner``, ``controller_learner``, ``planner_replay`` and ``controller_replay`` and
    implement :meth:`run_episode`, :meth:`update` and :meth:`greedy_eval`; a planner that does not learn (a
    frozen, published one: HiDe-RRT) has ``planner_learner`` and ``planner_replay`` ``None``, and nothing of it is
    checkpointed. The config has ``max_env_steps`` and ``target_success``; the counters ``reached_target_at``."""

    planner_learner: Any
    controller_learner: Any
    planner_replay: Any
    controller_replay: Any

    @abstractmethod
    def run_episode(self) -> dict[str, float]:
        """One training episode of both layers: at least ``steps``, ``success`` and ``subgoal_reach``."""

    @abstractmethod
    def update(self) -> dict[str, float]:
        """Both layers' updates after an episode: the losses to log."""

    @abstractmethod
    def greedy_eval(self) -> Any:
        """A greedy evaluation of the pair (an :class:`~hide.hierarchy.EvalResult`)."""

    def evaluation_columns(self, result: Any) -> dict[str, Any]:
        """More ``progress.csv`` columns from an evaluation (none by default)."""
        return {}

    def budget_left(self) -> bool:
        return bool(self.counters.env_steps < self.config.max_env_steps)

    def train_episode(self) -> EpisodeReport:
        stats = self.run_episode()
        losses = self.update()
        self.counters.episode += 1
        return EpisodeReport(steps=int(stats["steps"]), losses=losses,
                             rolling={"success": stats["success"], "reach": stats["subgoal_reach"]})

    def evaluate(self, losses: dict[str, float], rolling: dict[str, float]) -> dict[str, Any]:
        k = self.counters
        result = self.greedy_eval()
        if k.reached_target_at is None and result.success_rate >= self.config.target_success:
            k.reached_target_at = {"episode": k.episode, "env_steps": k.env_steps,
                                   "wall_clock_s": round(k.wall_clock_s, 2)}
        return {"train_success": rolling["success"], "train_subgoal_reach": rolling["reach"],
                "eval_success": result.success_rate, **self.evaluation_columns(result),
                "eval_mean_steps": result.mean_steps_success or float("nan"), **losses}

    def checkpoint_parts(self) -> dict[str, dict[str, torch.Tensor]]:
        planner = ({} if self.planner_learner is None else
                   {"planner_learner": self.planner_learner.checkpoint_tensors()})
        return {**planner, "controller_learner": self.controller_learner.checkpoint_tensors(),
                **({} if self.planner_replay is None else {"planner_replay": self.planner_replay.state_tensors()}),
                "controller_replay": self.controller_replay.state_tensors()}

    def restore_parts(self, parts: dict[str, torch.Tensor]) -> None:
        if self.planner_learner is not None:
            self.planner_learner.load_checkpoint_tensors(prefixed(parts, "planner_learner"))
        self.controller_learner.load_checkpoint_tensors(prefixed(parts, "controller_learner"))
        if self.planner_replay is not None:
            self.planner_replay.load_state_tensors(prefixed(parts, "planner_replay"))
        self.controller_replay.load_state_tensors(prefixed(parts, "controller_replay"))
