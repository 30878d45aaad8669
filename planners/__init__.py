"""planners: the MVProp planning layer (value map, learned attention window, subgoal selection, DQN learner)."""

if __name__ != "hide.planners":  # one name per module: never a second copy under the folder's name
    raise ImportError(f"this is the package 'hide.planners', imported here as {__name__!r} (the folder's name, "
                      "from a checkout on sys.path); import hide.planners instead (docs/architecture.md)")

from hide.planners.learner import PlannerLearner, PlannerLearnerConfig, PlannerReplay
from hide.planners.mvprop import MVProp
from hide.planners.planner import HiDePlanner, PlannerConfig, PlanResult

__all__ = ["HiDePlanner", "MVProp", "PlanResult", "PlannerConfig", "PlannerLearner", "PlannerLearnerConfig",
           "PlannerReplay"]
