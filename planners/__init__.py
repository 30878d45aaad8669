"""planners: the MVProp planning layer (value map, learned attention window, subgoal selection, DQN learner)."""

from planners.learner import PlannerLearner, PlannerLearnerConfig, PlannerReplay
from planners.mvprop import MVProp
from planners.planner import HiDePlanner, PlannerConfig, PlanResult

__all__ = ["HiDePlanner", "MVProp", "PlanResult", "PlannerConfig", "PlannerLearner", "PlannerLearnerConfig",
           "PlannerReplay"]
