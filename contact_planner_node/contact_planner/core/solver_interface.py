"""What the search needs from a posture generator.

The node implements :class:`PostureSolver` with concurrent ``SolvePosture`` service calls; tests use
a fake. A result is a posture-result dict (docs/contracts.md); only ``status == "solved"`` counts as
feasible, every other status (``infeasible``, ``iteration_limit``, ``time_limit``, ``solver_error``,
missing) makes the child infeasible.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

SOLVED = "solved"


class SolverUnavailable(RuntimeError):
    """The solver could not be reached or answered out of contract (transport failure, timeout of
    the transport, wrong number of results). The plan ends with status ``solver_error``."""


class Cancelled(Exception):
    """``solve_many`` stopped early because the plan was cancelled (or the planner is stopping):
    the batch's results are discarded and the plan ends with status ``cancelled`` at once,
    without waiting for the solves still running."""


@runtime_checkable
class PostureSolver(Protocol):
    def solve_many(self, requests: list[dict]) -> list[dict]:
        """Solve every posture request (possibly concurrently); results in the same order."""
        ...


def is_feasible(result) -> bool:
    return isinstance(result, dict) and result.get("status") == SOLVED
