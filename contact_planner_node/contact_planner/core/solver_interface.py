"""What the search needs from a posture generator.

The node implements :class:`PostureSolver` with concurrent ``SolvePosture`` service calls; tests use
a fake. A result is a posture-result dict (docs/contracts.md); only ``status == "solved"`` counts as
feasible, every other status (``unreachable``, ``infeasible``, ``not_found``, ``time_limit``,
``solver_error``, missing) refuses the child.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

SOLVED = "solved"
# Refusals that prove the posture does not exist (the generator's reach bounds), and those that
# only say a search found nothing (a local solver's verdicts, limits, failures): a planner
# solves the latter again with a larger budget before it answers no_plan.
PROVEN = ("unreachable",)
RETRYABLE = ("infeasible", "not_found", "time_limit", "solver_error")


# Lazy motions (run.py, SearchRun.enter): the request that asks for an entered child's motion is
# the child's request again, its request_id this suffix added; a solver sends it where the
# child was solved if it can (that generator's result cache holds the posture).
MOTION_REQUEST_SUFFIX = "/motion"


def repeated_request_id(request_id: str):
    """The request_id of the child request that a motion request repeats, or None."""
    if request_id.endswith(MOTION_REQUEST_SUFFIX):
        return request_id[:-len(MOTION_REQUEST_SUFFIX)]
    return None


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

    # Optional: ``concurrency() -> int``, how many requests it solves at once now (the node's:
    # the generators ready). With two or more, the search sends an entered child's motion
    # request and the child's expansion in one batch (run.py, SearchRun.enter_expanding), as
    # ``solve_many(requests, abandon_if=f)``: a solver with ``concurrency`` takes that keyword
    # and, when the first request's result makes ``f(result)`` true (the motion is not found),
    # returns at once, None for the requests it leaves unanswered (not sent, or abandoned).


def concurrency(solver) -> int:
    """How many requests ``solver`` solves at once: its ``concurrency()``, 1 without one."""
    method = getattr(solver, "concurrency", None)
    if method is None:
        return 1
    try:
        return max(1, int(method()))
    except (TypeError, ValueError):
        return 1


def is_feasible(result) -> bool:
    return isinstance(result, dict) and result.get("status") == SOLVED
