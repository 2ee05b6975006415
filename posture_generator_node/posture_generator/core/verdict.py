"""What a solve that returns no valid posture actually knows, and the sentence that says it.

A local solver never proves that a posture does not exist; only the reach bounds do. So a result
says which of these it is:

  unreachable   the link lengths, or a free body that no contact supports, prove that no
                configuration closes the contacts in equilibrium (Ipopt not run)
  infeasible    Ipopt converged to a point of local infeasibility from every start it was given
  not_found     no start reached a valid point before a limit ended it: the iteration budget,
                the stall rule, the collision rounds, or Ipopt giving up on its step
  time_limit    options.time_limit_s (CPU time of the solving thread) ended the last start
  solver_error  Ipopt failed (an internal error, not a property of the posture)

Only `unreachable` is a proof; a planner may try the others again with a larger budget.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SOLVED = "solved"
UNREACHABLE = "unreachable"
INFEASIBLE = "infeasible"
NOT_FOUND = "not_found"
TIME_LIMIT = "time_limit"
SOLVER_ERROR = "solver_error"
STATUSES = (SOLVED, UNREACHABLE, INFEASIBLE, NOT_FOUND, TIME_LIMIT, SOLVER_ERROR)

# Why one start ended without a valid posture (Attempt.stopped_by)
FEASIBLE = "feasible"
LOCAL_INFEASIBILITY = "local_infeasibility"
ITERATION_BUDGET = "iteration_budget"
STALL = "stall"
COLLISION_ROUNDS = "collision_rounds"
TIME = "time_limit"
IPOPT_GAVE_UP = "ipopt_gave_up"
IPOPT_ERROR = "ipopt_error"

IPOPT_LOCAL_INFEASIBILITY = 2
IPOPT_MAX_ITERATIONS = -1
IPOPT_TIME_CODES = (-4, -5, 5)    # max_cpu_time, max_wall_time, our callback at the deadline
IPOPT_GAVE_UP_CODES = (3, 4, -2, -3)  # tiny steps, diverging, restoration failed, step error


@dataclass
class Attempt:
    """One start of the feasibility phase."""
    start: str             # "request's guess", "scenario's guess", "perturbed guess 1", ...
    stopped_by: str        # FEASIBLE or one of the reasons above
    iterations: int
    violation: float
    ipopt_status: int = 0
    budget: int = 0        # the iterations this start was given

    def as_dict(self) -> dict:
        violation = self.violation if np.isfinite(self.violation) else 1e300
        return {"start": self.start, "stopped_by": self.stopped_by,
                "iterations": int(self.iterations), "max_constraint_violation": float(violation)}


def stop_reason(ipopt_status: int, stalled: bool, out_of_time: bool) -> str:
    """Why an Ipopt run ended at a point that violates a constraint."""
    if stalled:
        return STALL
    if out_of_time or ipopt_status in IPOPT_TIME_CODES:
        return TIME
    if ipopt_status == IPOPT_LOCAL_INFEASIBILITY:
        return LOCAL_INFEASIBILITY
    if ipopt_status == IPOPT_MAX_ITERATIONS:
        return ITERATION_BUDGET
    if ipopt_status in IPOPT_GAVE_UP_CODES or ipopt_status >= 0:
        return IPOPT_GAVE_UP
    return IPOPT_ERROR


def status_of(attempts: list[Attempt]) -> str:
    """The verdict of a feasibility search from the reasons its starts ended."""
    reasons = [a.stopped_by for a in attempts]
    if FEASIBLE in reasons:
        return SOLVED
    if reasons and all(r == LOCAL_INFEASIBILITY for r in reasons):
        return INFEASIBLE
    if reasons and reasons[-1] == TIME:
        return TIME_LIMIT
    if reasons and all(r == IPOPT_ERROR for r in reasons):
        return SOLVER_ERROR
    return NOT_FOUND


_REASON_TEXT = {
    LOCAL_INFEASIBILITY: "converged to a point of local infeasibility",
    ITERATION_BUDGET: "used its budget of {budget} iterations (options.max_iterations = "
                      "{max_iterations}{halved})",
    STALL: "stopped by the stall rule: the violation did not halve in {stall_iterations} "
           "iterations (options.stall_iterations)",
    COLLISION_ROUNDS: "kept meeting new collisions after {collision_rounds} rounds of added pairs",
    TIME: "ran out of time (options.time_limit_s = {time_limit_s:g} s of CPU time)",
    IPOPT_GAVE_UP: "{gave_up}",
    IPOPT_ERROR: "failed inside the solver (Ipopt status {code})",
}
_GAVE_UP = {3: "could not find a step that makes progress", 4: "diverged",
            -2: "could not find a less violating point (restoration failed)",
            -3: "could not compute a step"}

_ADVICE = {
    INFEASIBLE: "Ipopt does not prove infeasibility: a planner retries it with more starts; to "
                "retry yourself, give another initial_guess or raise options.restarts",
    NOT_FOUND: "the posture may still exist: raise options.max_iterations or options.restarts, "
               "or give an initial_guess nearer a solution",
    TIME_LIMIT: "raise options.time_limit_s (the node caps it at its max_solve_time_s "
                "parameter)",
    SOLVER_ERROR: "this is not a property of the posture: send the request again, and report it "
                  "if it repeats",
}


def message(status: str, attempts: list[Attempt], options: dict, worst: str,
            collision_rounds: int) -> str:
    """One sentence a user can act on: what was tried, what stopped it, what is left, what to
    change."""
    if status == SOLVED:
        return ""
    fields = {"max_iterations": options.get("max_iterations"),
              "stall_iterations": options.get("stall_iterations"),
              "time_limit_s": float(options.get("time_limit_s") or 0.0),
              "collision_rounds": collision_rounds}

    def why(a):
        halved = ", halved for a perturbed start" if a.start.startswith("perturbed") else ""
        return _REASON_TEXT[a.stopped_by].format(
            **fields, code=a.ipopt_status, budget=a.budget, halved=halved,
            gave_up=_GAVE_UP.get(a.ipopt_status, f"stopped (Ipopt status {a.ipopt_status})"))
    tried = "; ".join(f"from the {a.start}, it {why(a)} after {a.iterations} iterations"
                      for a in attempts)
    subject = {INFEASIBLE: "no valid posture found (locally infeasible from every start)",
               NOT_FOUND: "no valid posture found",
               TIME_LIMIT: "no valid posture found in the time allowed",
               SOLVER_ERROR: "the solver failed"}[status]
    left = f"; the largest violation left: {worst}" if worst else ""
    advice = _ADVICE[status]
    return f"{subject}: {tried}{left}. {advice[0].upper()}{advice[1:]}."


def unreachable_message(reason: str) -> str:
    return (f"no configuration can close these contacts: {reason} (a proof from the model "
            "alone; Ipopt was not run)")


def worst_violation(nlp, x) -> str:
    """The constraint farthest from holding at x, in the user's terms and units.

    Rows are compared in Ipopt's scaled units (metres and radians x 10, forces and torques in
    units of the load they carry) so that a millimetre is not outweighed by a newton."""
    nlp.max_violation(x)
    _, x_scale, g_scale = nlp.scaling()
    row_violation = np.maximum(nlp.cl - nlp.g, 0.0) + np.maximum(nlp.g - nlp.cu, 0.0)
    bound_violation = np.maximum(nlp.lb - x, 0.0) + np.maximum(x - nlp.ub, 0.0)
    scaled_rows = row_violation * g_scale
    scaled_bounds = bound_violation * x_scale
    if max(scaled_rows.max(initial=0.0), scaled_bounds.max(initial=0.0)) <= 0.0:
        return ""
    if scaled_bounds.max(initial=0.0) > scaled_rows.max(initial=0.0):
        column = int(np.argmax(scaled_bounds))
        return f"{_variable_label(nlp, column)} beyond its bound by {bound_violation[column]:.3g}"
    row = int(np.argmax(scaled_rows))
    start = 0
    for block in nlp.blocks:
        if row < start + block.size:
            return _row_label(nlp, block, row - start, row_violation[row], nlp.g[row])
        start += block.size
    return ""


def _row_label(nlp, block, index, amount, value) -> str:
    kind = type(block).__name__
    contact = getattr(block, "contact", None)
    if kind == "ContactPose":
        what = "apart" if index < 3 else "turned from facing each other"
        unit = "m" if index < 3 else "rad"
        return f"contact {contact.id}: its surfaces {amount:.3g} {unit} {what}"
    if kind == "PatchInside":
        return f"contact {contact.id}: a corner {amount:.3g} m outside surface {contact.b.name}"
    if kind == "FrictionCones":
        return f"contact {contact.id}: a corner force {amount:.3g} N outside its friction cone"
    if kind == "StaticTorques":
        return _torque_label(nlp.system, index, amount, value)
    if kind == "CollisionMargins":
        first, second = block.pairs[index]
        items = nlp.system.geometries
        return (f"{items[first].entity}/{items[first].link} and {items[second].entity}/"
                f"{items[second].link} {amount:.3g} m closer than the collision margin")
    return f"{kind} row {index}: {amount:.3g}"


def _torque_label(system, dof, amount, value) -> str:
    joint = _joint_of_dof(system.model, dof)
    name = system.model.names[joint]
    if dof in set(int(d) for d in system.unactuated_dofs):
        entity = name.split("/", 1)[0]
        return f"static equilibrium of {entity}: {amount:.3g} N or N m unbalanced"
    limit = float(system.effort[dof])
    return f"torque of {name}: {abs(value):.4g} N m against its limit of {limit:.4g} N m"


def _variable_label(nlp, column) -> str:
    model = nlp.system.model
    if column < nlp.layout.nv:
        return f"joint {model.names[_joint_of_dof(model, column)]}"
    for contact in nlp.contacts:
        start = nlp.layout.offsets[contact.id]
        if start <= column < start + 15:
            return f"contact {contact.id}'s " + ("location" if column < start + 3 else "force")
    return f"variable {column}"


def _joint_of_dof(model, dof) -> int:
    for joint_id in range(1, model.njoints):
        joint = model.joints[joint_id]
        if joint.idx_v <= dof < joint.idx_v + joint.nv:
            return joint_id
    return 0
