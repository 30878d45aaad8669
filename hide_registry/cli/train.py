"""`hide train`: joint HiDe training, resumable (run the same command again to continue)."""

from __future__ import annotations

import json
import signal
from dataclasses import fields
from pathlib import Path
from typing import Any

import typer

from hide.configs import field_types, parse_field_value

BODIES = ("ball", "ant", "humanoid", "arm", "reacher3d")
ROWS_AT_LEAST = 10
"""``--episodes N`` below ``ROWS_AT_LEAST`` × the config's ``eval_every`` evaluates every ``N // ROWS_AT_LEAST``
episodes instead, so that a short run's ``progress.csv`` still has rows to plot."""


def parse_overrides(items: list[str], config_cls: type) -> dict[str, Any]:
    """``key=value`` texts → typed overrides of a training config dataclass: ``key`` is a field of
    ``config_cls`` (its declared type parses the value; text that does not parse is rejected) or
    ``controller.KNOB`` / ``planner.KNOB`` for a field of that layer's learner config, ``planner_layer.KNOB`` for
    one of the planner layer's own config (:class:`~hide.planners.planner.PlannerConfig`). ``ValueError``
    names the item and what was expected."""
    from hide.controllers.ddpg import DDPGConfig
    from hide.planners.learner import PlannerLearnerConfig
    from hide.planners.planner import PlannerConfig
    from hide.training.export import LEARNER_PREFIX

    classes = {"controller_learner": DDPGConfig, "planner_learner": PlannerLearnerConfig,
               "planner_config": PlannerConfig, **getattr(config_cls, "LEARNER_CONFIGS", {})}
    learners = {prefix: (name, classes[name])
                for name, prefix in LEARNER_PREFIX.items() if name in field_types(config_cls)}
    plain = sorted(k for k in field_types(config_cls) if k not in LEARNER_PREFIX)
    out: dict[str, Any] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        key = key.strip().replace("-", "_")
        prefix, dot, knob = key.partition(".")
        try:
            if not sep:
                raise ValueError("expected key=value")
            if dot:
                if prefix not in learners:
                    raise ValueError(f"unknown prefix {prefix!r}; learner knobs are "
                                     f"{', '.join(p + '.KNOB' for p in learners)}")
                field_name, learner_cls = learners[prefix]
                value = parse_field_value(learner_cls, knob, raw)
                out.setdefault(field_name, {})[knob] = list(value) if isinstance(value, tuple) else value
            elif key in plain:
                out[key] = parse_field_value(config_cls, key, raw)
            else:
                raise ValueError(f"unknown key {key!r}; keys: {', '.join(plain)}, "
                                 f"{', '.join(p + '.KNOB' for p in learners)}")
        except ValueError as exc:
            raise ValueError(f"--set {item!r}: {exc}") from None
    return out


def _check_run_dir(run_dir: Path) -> None:
    """``ValueError`` (before anything is built or written) if ``run_dir`` cannot be a run's folder: it, or the
    nearest existing folder above it, is a file, or that folder is not writable."""
    import os

    probe = run_dir
    while not probe.exists() and probe.parent != probe:
        probe = probe.parent
    if not probe.is_dir():
        raise ValueError(f"--run-dir {run_dir}: {'it' if probe == run_dir else probe} is a file, not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise ValueError(f"--run-dir {run_dir}: {probe} is not writable")


def _fail(message: str) -> typer.Exit:
    typer.echo(f"error: {message}", err=True)
    return typer.Exit(2)


def register(app: typer.Typer) -> None:
    """Add ``hide train``."""

    @app.command("train")
    def train(
        body: str = typer.Argument(..., help="Body to train: ball, ant or humanoid (planner and controller, jointly), "
                                                 "arm (the push controller, on the empty table; with --maze "
                                                 "random, a planner on random table layouts over a frozen push "
                                                 "controller), or reacher3d (3-D planner and joint-space "
                                                 "controller, jointly)."),
        maze: str = typer.Option(None, help="Suite whose training layout is used: simple, complex (the default), "
                                            "arena (controller pre-training) or random (a new random layout "
                                            "every episode)."),
        method: str = typer.Option("hide", help="hide (the functional decomposition: a planner over the map on "
                                                "a proprioceptive controller), hac or hiro (the flat HRL baselines "
                                                "of the paper's Table I: both levels see the body's state, no map; "
                                                "ball, ant or humanoid on a simple/complex training layout), or "
                                                "locomotion (a legged body's controller alone in the open arena, "
                                                "dense reward, TD3 + hindsight), or ppo (the same task on many "
                                                "arena copies at once, PPO: the humanoid's)."),
        seed: int = typer.Option(0, help="Random seed (numpy, torch, environment)."),
        episodes: int = typer.Option(None, help="Training episodes (default: the config's)."),
        run_dir: Path = typer.Option(None, help="Where checkpoints and logs go (default runs/<body>-<maze>-s<seed>)."),
        set_: list[str] = typer.Option([], "--set", help="Override a config field, typed by its declaration: "
                                       "--set planner_updates=20, --set flip_ends_episode=true; learner knobs "
                                       "as --set controller.lr_actor=3e-4 or --set planner.lr=3e-4; the planner "
                                       "layer's own config as --set planner_layer.reach_map=true."),
        stop_after: float = typer.Option(None, help="Stop (after checkpointing) after this many minutes."),
        until_episode: int = typer.Option(None, min=1, help="Pause (after checkpointing) at this episode; run "
                                                            "again with a larger value, or without, to go on."),
        keep_snapshots: bool = typer.Option(False, help="At every evaluation also export the layers to "
                                            "<run_dir>/kept/episode-N/ (to choose a checkpoint on validation "
                                            "afterwards: scripts/select_snapshot.py)."),
        progress: bool = typer.Option(True, help="Show the progress line (episodes, ETA, success)."),
    ) -> None:
        """Train planner and controller jointly (HAC hindsight, resumable checkpoints, periodic evaluation);
        for ``arm``, the push controller alone (HER with scripted demonstrations, no obstacles); with
        ``--method hac`` / ``--method hiro``, the flat HRL baselines (both levels see the body's state and no map).

        Ctrl-C or SIGTERM stops after the current episode and writes a checkpoint first; run the same
        command again to resume (the elapsed time carries on)."""
        from hide.extras import MissingExtraError
        from hide.training.export import export_run
        from hide.training.flat_hrl import METHODS, FlatTrainConfig, FlatTrainer
        from hide.training.hac import TrainConfig, Trainer
        from hide.training.hiro import HiroTrainConfig, HiroTrainer
        from hide.training.locomotion import LocomotionTrainConfig, LocomotionTrainer
        from hide.training.ppo import PPOLocomotionConfig, PPOLocomotionTrainer
        from hide.training.progress import format_duration
        from hide.training.push_training import PushTrainConfig, PushTrainer
        from hide.training.reacher3d import Reacher3DTrainConfig, Reacher3DTrainer

        if body not in BODIES:
            raise _fail(f"unknown body {body!r}; expected one of {', '.join(BODIES)}")
        if method not in ("hide", "locomotion", "ppo", *METHODS):
            raise _fail(f"unknown method {method!r}; expected hide, locomotion, ppo or one of {', '.join(METHODS)}")
        locomotion = method in ("locomotion", "ppo")
        loco_config, loco_trainer = ((PPOLocomotionConfig, PPOLocomotionTrainer) if method == "ppo" else
                                     (LocomotionTrainConfig, LocomotionTrainer))
        flat = method not in ("hide", "locomotion", "ppo")
        if flat and body in ("arm", "reacher3d"):
            raise _fail(f"--method {method} trains the maze bodies (ball, ant, humanoid), not {body}")
        push = body == "arm" and maze is None  # the push controller; with a maze, a planner over the table
        maze = maze or "complex"
        flat_config = HiroTrainConfig if method == "hiro" else FlatTrainConfig
        config_cls = (loco_config if locomotion else flat_config if flat else PushTrainConfig if push else
                      Reacher3DTrainConfig if body == "reacher3d" else TrainConfig)
        try:
            overrides = parse_overrides(set_, config_cls)
            if episodes is not None:
                overrides["episodes"] = episodes
                every = next((f.default for f in fields(config_cls) if f.name == "eval_every"), None)
                if (not locomotion and "eval_every" not in overrides and isinstance(every, int)
                        and episodes < ROWS_AT_LEAST * every):
                    # a short run still logs enough rows to plot: at least ROWS_AT_LEAST (--set eval_every=N wins)
                    overrides["eval_every"] = max(1, episodes // ROWS_AT_LEAST)
            if locomotion:
                config: Any = loco_config(body=body, seed=seed, **overrides)
                run_dir = run_dir or Path("runs") / f"{body}-{method}-s{seed}"
            elif push:
                config = PushTrainConfig(seed=seed, **overrides)
                run_dir = run_dir or Path("runs") / f"arm-table-s{seed}"
            elif body == "reacher3d":
                config = Reacher3DTrainConfig(seed=seed, **overrides)
                run_dir = run_dir or Path("runs") / f"reacher3d-s{seed}"
            elif flat:
                config = flat_config(method=method, body=body, maze=maze, seed=seed, **overrides)
                run_dir = run_dir or Path("runs") / f"{method}-{body}-{maze}-s{seed}"
            else:
                config = TrainConfig(body=body, maze=maze, seed=seed, **overrides)
                run_dir = run_dir or Path("runs") / f"{body}-{maze}-s{seed}"
            _check_run_dir(run_dir)
            # Builds everything and reads a checkpoint if there is one; creates nothing on disk.
            trainer_cls = (loco_trainer if locomotion else
                           (HiroTrainer if method == "hiro" else FlatTrainer) if flat else
                           PushTrainer if push else Reacher3DTrainer if body == "reacher3d" else Trainer)
            trainer: Any = trainer_cls(config, run_dir)
        except (ValueError, KeyError, MissingExtraError) as exc:  # bad options, another run's folder
            raise _fail(str(exc).strip('"')) from None
        trainer.keep_snapshots = keep_snapshots
        k = trainer.counters
        if k.episode:
            typer.echo(f"resuming {run_dir} at episode {k.episode} ({k.env_steps:,} env steps, "
                       f"{format_duration(k.wall_clock_s)} trained so far)")
        try:
            run_dir.mkdir(parents=True, exist_ok=True)  # what train() does first; here its failure is one line
        except OSError as exc:
            raise _fail(f"--run-dir {run_dir}: cannot create it: {exc.strerror}") from None
        counters = trainer.train(progress=progress, stop_after_s=None if stop_after is None else stop_after * 60,
                                 until_episode=until_episode)
        if trainer.interrupted is not None:
            name = signal.Signals(trainer.interrupted).name
            typer.echo(f"{name}: checkpoint written at episode {counters.episode} in {run_dir}; run the same "
                       "command again to resume", err=True)
            raise typer.Exit(128 + trainer.interrupted)
        export = export_run(trainer)
        typer.echo(json.dumps({"run_dir": str(run_dir), "episode": counters.episode,
                               "env_steps": counters.env_steps, "wall_clock_s": round(counters.wall_clock_s, 1),
                               "reached_target_at": getattr(counters, "reached_target_at", None),
                               "export": {k: str(v) for k, v in export.items()}}, indent=2))
