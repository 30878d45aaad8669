"""The robot-arm body: a robosuite Panda pushing a cube around obstacles on a 9 × 9-cell table grid.

* :mod:`hide.agents.arm.table` — table-grid geometry (5 cm cells), the no-fence random layouts and the two
  bundled 500-layout evaluation sets (``agents/data/table-{simple,complex}-random.maze``);
* :mod:`hide.agents.arm.push_env` — :class:`ArmPushEnv`, the gymnasium env (robosuite imports lazily).

:func:`register_arm_envs` adds the gymnasium ids (entry-point strings only):

* ``hide/ArmPushTable-v0`` — the empty table, random cube start and goal (push-controller training);
* ``hide/ArmPush-simple-random-v0`` / ``hide/ArmPush-complex-random-v0`` — the evaluation sets.
"""

from __future__ import annotations

from typing import Any

from hide.agents.arm.table import (
    CELL_SIZE,
    GRID_CELLS,
    RANDOM_SETS,
    empty_table_layout,
    load_random_set,
    random_table_layout,
    random_table_layouts,
)

__all__ = ["CELL_SIZE", "GRID_CELLS", "RANDOM_SETS", "ArmPushEnv", "empty_table_layout", "load_random_set",
           "random_table_layout", "random_table_layouts", "register_arm_envs"]


def register_arm_envs() -> None:
    """Register the arm's gymnasium ids (idempotent; nothing heavy is imported)."""
    from gymnasium.envs.registration import register, registry

    def add(env_id: str, entry_point: str, **kwargs: object) -> None:
        if env_id not in registry:
            register(id=env_id, entry_point=entry_point, kwargs=kwargs, disable_env_checker=True)

    add("hide/ArmPushTable-v0", "hide.agents.arm.push_env:make_arm_table_env")
    for suite in RANDOM_SETS:
        add(f"hide/ArmPush-{suite}-random-v0", "hide.agents.arm.push_env:make_arm_random_env", suite=suite)


def __getattr__(name: str) -> Any:
    # ArmPushEnv lives behind a lazy import: robosuite takes seconds to import.
    if name == "ArmPushEnv":
        from hide.agents.arm.push_env import ArmPushEnv

        return ArmPushEnv
    raise AttributeError(f"module 'hide.agents.arm' has no attribute {name!r}")
