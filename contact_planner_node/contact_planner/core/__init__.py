"""Contact-planner search core (plain Python, no ROS): see search.plan and docs/contracts.md."""

from .metric import Goal, MetricError, Weights, is_goal, metric
from .postures import TRANSFER, TRANSIT, Adjacent, adjacent_postures, is_valid_posture
from .problem import GREEDY, OPTIMAL, Budgets, PlanningProblem, ProblemError
from .run import PLAN_STATUSES
from .search import plan
from .solver_interface import SOLVED, PostureSolver, SolverUnavailable, is_feasible

__all__ = ["Adjacent", "Budgets", "GREEDY", "Goal", "MetricError", "OPTIMAL", "PLAN_STATUSES",
           "PlanningProblem", "PostureSolver", "ProblemError", "SOLVED", "SolverUnavailable",
           "TRANSFER", "TRANSIT", "Weights", "adjacent_postures", "is_feasible", "is_goal",
           "is_valid_posture", "metric", "plan"]
