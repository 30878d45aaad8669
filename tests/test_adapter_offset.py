"""The adapter's offset is applied: the planner sees ``scale * xy + offset``, subgoals come back inverted."""

from __future__ import annotations

import numpy as np

from hide.agents.maze import Layout
from hide.composer import Adapter
from hide.hierarchy import HierarchicalAgent
from hide.interface import GridSpec, InterfaceSpec, SubgoalSpec
from hide.planners.planner import PlanResult


class RecordingPlanner:
    """Sends the agent one metre east of where it is, in the planner's world; records what it was shown."""

    def __init__(self) -> None:
        self.seen: list[np.ndarray] = []

    def interface(self) -> InterfaceSpec:
        return InterfaceSpec(kind="planner", body="any", subgoal=SubgoalSpec(), grid=GridSpec(4.0, 4))

    def plan(self, occupancy, frame, pos_xy, goal_xy) -> PlanResult:  # noqa: ANN001 - the planner protocol
        self.seen.append(np.asarray(pos_xy))
        target = np.asarray(pos_xy) + [1.0, 0.0]
        zero = np.zeros((2, 2))
        return PlanResult(target - pos_xy, "relative", target - pos_xy, target, (0, 0), zero, zero,
                          np.zeros(occupancy.shape), np.ones(occupancy.shape), 0.0)


class StillController:
    def interface(self) -> InterfaceSpec:
        return InterfaceSpec(kind="controller", body="any", subgoal=SubgoalSpec(threshold=0.01), horizon=5)

    def act(self, obs, goal) -> np.ndarray:  # noqa: ANN001
        return np.zeros(2, np.float32)


def test_offset_and_scale_map_both_ways() -> None:
    planner = RecordingPlanner()
    layout = Layout(("#######", "#S...G#", "#######"))
    agent = HierarchicalAgent(planner, StillController(), adapter=Adapter(scale=2.0, offset=(1.0, -0.5)))
    agent.reset(layout, cell_size=2.0)  # 4 m cells in the planner's world, like the planner's own
    subgoal = agent.replan(np.array([0.5, 0.25]), np.array([3.0, 0.0]))
    np.testing.assert_allclose(planner.seen[-1], [2.0, 0.0])         # 2 * (0.5, 0.25) + (1, -0.5)
    np.testing.assert_allclose(subgoal, [0.5 + 0.5, 0.25])           # one planner metre east = half a metre here
    plain = HierarchicalAgent(planner, StillController(), adapter=Adapter(scale=2.0))
    plain.reset(layout, cell_size=2.0)
    plain.replan(np.array([0.5, 0.25]), np.array([3.0, 0.0]))
    np.testing.assert_allclose(planner.seen[-1], [1.0, 0.5])
