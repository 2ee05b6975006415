"""PostureGenerator: one request in, one verified posture result out."""
import time

import cyipopt
import numpy as np
import pinocchio as pin

from . import compiled as compiled_models
from . import errors
from .constraints import Layout, PairDistances
from .errors import RequestError
from .kinematics import Kinematics
from .nlp import FEASIBILITY_TOLERANCE, PostureNLP
from .reach import ReachBounds
from .result import build_result
from .spatial import FLIP_X, pose_to_se3, rot_z
from .system import FLOATING_KINDS, clip_to_limits, set_joints

DEFAULT_REGULARIZATION = 1e-3
DEFAULT_OPTIONS = {"max_iterations": 150, "optimization_iterations": 60, "restarts": 1, "time_limit_s": 10.0, "tolerance": 1e-6,
                   "collision_margin": None, "hessian": "limited-memory", "stall_iterations": None,
                   "reach_check": True}
ACTIVATION_DISTANCE = 0.15
# The feasibility phase gives up when its constraint violation has not halved within this many
# iterations (options.stall_iterations): the violation of an unreachable contact plateaus from
# the first tens of iterations. Tuned on quasi-Newton runs; exact Newton plateaus on its way to
# feasible points too, so there the default is to use the whole budget.
DEFAULT_STALL_ITERATIONS = {"limited-memory": 20, "exact": 0}
MAX_COLLISION_ROUNDS = 4

IPOPT_SOLVED = (0, 1)
IPOPT_INFEASIBLE = (2, 3, 4, -2)
IPOPT_ITERATIONS = (-1,)
IPOPT_TIME = (-4, -5)
IPOPT_USER_STOP = 5  # our intermediate callback stops at the wall-clock deadline


class _Problem:
    """What stays the same across the phases and collision rounds of one solve."""

    def __init__(self, contacts, fixed, goal, candidates, margin, options, deadline):
        self.contacts, self.fixed, self.goal = contacts, fixed, goal
        self.candidates, self.margin, self.options, self.deadline = candidates, margin, options, deadline
        self.max_iterations = int(options["max_iterations"])
        stall = options["stall_iterations"]
        self.stall_iterations = int(DEFAULT_STALL_ITERATIONS[options["hessian"]] if stall is None
                                    else stall)


class _Phase:
    """The outcome of one phase: its last NLP, point, status and bookkeeping."""

    def __init__(self):
        self.nlp, self.x, self.active = None, None, []
        self.status, self.converged, self.feasible = "solver_error", False, False
        self.iterations, self.violation = 0, float("inf")
        self.info = {"status": -199, "status_msg": b"not run"}


class PostureGenerator:
    """Solves postures of one System; the System (models, geometry) is built once and reused."""

    def __init__(self, system, compiled=None, compile_after: int = 1):
        """compiled: where compiled models come from (default: the process's shared
        compiled.CompiledModels); compile_after: how many solves of this System before its model
        is compiled (the service waits for repeated requests of an inline system)."""
        self.system = system
        self._pair_distances = PairDistances(system)
        self._reach = ReachBounds(system)
        self._models = compiled if compiled is not None else compiled_models.shared_models()
        self._compile_after = int(compile_after)
        self._solves = 0
        self._spec = self._key = None
        self._compiled = None

    def compiled_model(self, wait: bool = False):
        """The System's compiled model (None while it is being built, or without a compiler:
        the Python callbacks serve meanwhile). wait: block until the build has finished."""
        if self._compiled is None and self._models.status == "ready":
            if self._spec is None:
                self._spec = compiled_models.model_spec(self.system)
                self._key = compiled_models.spec_key(self._spec)
            model = (self._models.wait(self._spec, self._key) if wait else
                     self._models.request(self._spec, self._key, self.system.name))
            self._compiled = model.fresh() if model is not None else None
        return self._compiled

    def derivatives(self) -> str:
        """How this System's derivatives are evaluated now, for the result and the logs."""
        if self._compiled is not None:
            return "compiled"
        if self._models.status != "ready":
            return f"python ({self._models.status})"
        failure = self._models.failure(self._key) if self._key else None
        if failure:
            return f"python (the compile failed: {failure})"
        return "python (compiled model not built yet)"

    def solve(self, request: dict) -> dict:
        system = self.system
        contact_ids = list(request.get("contacts", []))
        system.check_posture(contact_ids, "contacts")
        contacts = [system.contacts[c] for c in contact_ids]
        options = {**DEFAULT_OPTIONS, **request.get("options", {})}
        margin = options["collision_margin"]
        margin = system.margin if margin is None else float(margin)
        fixed = self._fixed_locations(request.get("fixed_locations", {}), contact_ids)
        q_ref = self._initial_configuration(request.get("initial_guess", {}))
        goal = self._goal(request.get("goal", system.scenario.get("goal")))
        weights = {**system.scenario.get("weights", {}), **request.get("weights", {})}

        started = time.perf_counter()
        self._solves += 1
        if self._solves >= self._compile_after:
            self.compiled_model()
        deadline = started + float(options["time_limit_s"])
        candidates = system.collision_pairs(contacts)
        problem = _Problem(contacts, fixed, goal, candidates, margin, options, deadline)
        unreachable = self._reach.unreachable(contacts) if options["reach_check"] else None
        if unreachable:
            final = self._unreachable(problem, q_ref, weights)
        else:
            final = self._solve_phases(problem, q_ref, weights)
        solver = {"iterations": int(final.iterations), "time_s": time.perf_counter() - started,
                  "max_constraint_violation": final.violation,
                  "ipopt_status": int(final.info["status"]),
                  "ipopt_message": _text(final.info["status_msg"]),
                  "optimal": bool(final.status == "solved" and final.converged),
                  "collision_pairs_checked": len(candidates),
                  "collision_pairs_constrained": len(final.active),
                  "derivatives": self.derivatives()}
        if unreachable:
            solver["unreachable"] = unreachable
        result = build_result(system, request, final.nlp, final.x, final.status, solver, goal, margin)
        result["solver"]["time_s"] = time.perf_counter() - started   # the whole call, result included
        return result

    def _solve_phases(self, problem, q_ref, weights):
        """Phase 1 decides feasibility: only the small regularisation as objective, which Ipopt
        solves in a few tens of iterations. Phase 2 then minimises the thesis's objective from
        that feasible point and keeps the best feasible iterate it passes through, so a
        quasi-Newton run that does not settle still returns a valid, improved posture."""
        options = problem.options
        feasibility = {"object_distance": 0.0, "torque": 0.0,
                       "regularization": weights.get("regularization", DEFAULT_REGULARIZATION)}
        phase1 = self._find_feasible(problem, q_ref, feasibility, int(options["restarts"]))
        if phase1.status != "solved":
            return phase1
        problem.max_iterations = int(options["optimization_iterations"])
        phase2 = self._solve_phase(problem, phase1.nlp.kin.q, _recentre(phase1.nlp, phase1.x),
                                   phase1.active, weights, keep_best=True)
        final = phase2 if phase2.feasible else self._reevaluate(problem, phase1, weights)
        final.iterations += phase1.iterations
        return final

    def _unreachable(self, problem, q_ref, weights):
        """The reach bounds' infeasible verdict, described at the starting point (Ipopt not run)."""
        q, x, active = self._starting_point(q_ref, problem.contacts, problem.fixed,
                                            problem.candidates, problem.margin)
        outcome = _Phase()
        outcome.nlp = self._nlp(problem, q, weights, active)
        outcome.x, outcome.active, outcome.status = x, active, "infeasible"
        outcome.info = {"status": -199, "status_msg": b"not run: the contacts are out of reach"}
        outcome.violation = outcome.nlp.max_violation(x)
        return outcome

    def _find_feasible(self, problem, q_ref, weights, restarts):
        """Phase 1 from the request's guess, then (multi-start) from the scenario's."""
        phase = None
        for start in self._starts(q_ref, restarts):
            attempt = self._solve_phase(problem, *self._starting_point(
                start, problem.contacts, problem.fixed, problem.candidates, problem.margin),
                weights, first_feasible=True)
            if phase is not None:
                attempt.iterations += phase.iterations
            phase = attempt
            if attempt.status in ("solved", "time_limit"):
                break
        if phase.status == "iteration_limit":
            # A local solver never proves infeasibility; a whole iteration budget without one
            # point that satisfies every constraint is our verdict that none is within reach.
            phase.status = "infeasible"
        return phase

    def _starts(self, q_ref, restarts):
        """The requested initial guess, then (multi-start) the scenario's own initial guess."""
        yield q_ref
        if restarts > 0 and not np.allclose(q_ref, self.system.q_default):
            yield self.system.q_default

    def _starting_point(self, q, contacts, fixed, candidates, margin):
        q = self._seat_free_entities(q, contacts, fixed)
        kin = Kinematics(self.system, q, np.zeros(self.system.model.nv))
        return q, self._initial_point(kin, contacts, fixed), self._near_pairs(kin, candidates, margin)

    def _solve_phase(self, problem, q_ref, x, active, weights, keep_best=False, first_feasible=False):
        """Ipopt on the posture NLP, adding collision pairs found too close, until none is."""
        system = self.system
        outcome = _Phase()
        start, restarted = (q_ref, x), False
        for round_index in range(MAX_COLLISION_ROUNDS):
            nlp = self._nlp(problem, q_ref, weights, active)
            nlp.keep_best = keep_best or first_feasible
            nlp.stop_when_feasible = first_feasible
            nlp.stall_window = problem.stall_iterations if first_feasible else None
            remaining = problem.deadline - time.perf_counter()
            if remaining <= 0:
                outcome.status = "time_limit"
                if outcome.nlp is None:  # out of time before the first run: report the start
                    outcome.nlp, outcome.x, outcome.active = nlp, x, active
                break
            x, info = self._run_ipopt(nlp, x, problem.max_iterations, problem.options, remaining)
            outcome.iterations += nlp.iterations
            outcome.info = info
            if nlp.keep_best and nlp.best_x is not None and _status_of(info["status"]) != "solved":
                x = nlp.best_x  # the best feasible iterate of a run that did not converge
                outcome.converged = False
            else:
                outcome.converged = _status_of(info["status"]) == "solved"
            outcome.nlp, outcome.x, outcome.active = nlp, x, active
            violation = nlp.max_violation(x)  # evaluates at x before distances are looked at
            feasible = violation <= FEASIBILITY_TOLERANCE
            outcome.status = "solved" if feasible else _status_of(info["status"])
            if nlp.stalled and not feasible:
                outcome.status = "iteration_limit"   # no progress towards feasibility
            if outcome.status == "solved" and not feasible:
                outcome.status = "infeasible"
            if not feasible and keep_best and round_index > 0 and not restarted:
                # The objective phase began at a valid posture: when a round with the pairs
                # that came close fails from that round's (colliding) point, go back to the
                # phase's start, which satisfies them all, and optimise with them from there.
                (q_ref, x), restarted = start, True
                continue
            if not feasible:
                break
            violated = self._violated_pairs(nlp, problem.candidates, active, problem.margin)
            if not violated:
                break
            # Pairs that came close only at this solution: constrain them and solve again from it.
            active = sorted(set(active) | set(violated)
                            | set(self._near_pairs(nlp.kin, problem.candidates, problem.margin)))
            x = _recentre(nlp, x)
            q_ref = nlp.kin.q
            outcome.status = "infeasible"  # unless the next round clears them
        if outcome.nlp is not None:
            outcome.violation = outcome.nlp.max_violation(outcome.x)
        outcome.feasible = outcome.status == "solved"
        return outcome

    def _nlp(self, problem, q_ref, weights, active):
        return PostureNLP(self.system, problem.contacts, q_ref, problem.fixed, problem.goal, weights,
                          active, problem.margin, compiled=self._compiled)

    def _reevaluate(self, problem, phase, weights):
        """Phase 1's posture described with the full objective (when phase 2 found nothing better)."""
        nlp = self._nlp(problem, phase.nlp.kin.q, weights, phase.active)
        outcome = _Phase()
        outcome.nlp, outcome.x, outcome.active = nlp, _recentre(phase.nlp, phase.x), phase.active
        outcome.status, outcome.info, outcome.converged = "solved", phase.info, False
        outcome.violation = nlp.max_violation(outcome.x)
        outcome.feasible = True
        return outcome

    # --- request parts -------------------------------------------------------------------------
    def _fixed_locations(self, fixed, contact_ids):
        values = {}
        for contact_id, location in fixed.items():
            if contact_id not in contact_ids:
                raise RequestError(errors.UNKNOWN_CONTACT, f"fixed_locations/{contact_id}",
                                   f"contact {contact_id!r} is not in the requested contacts")
            values[contact_id] = np.array([location["x"], location["y"], location["theta"]], float)
        return values

    def _initial_configuration(self, guess):
        system = self.system
        q = system.q_default.copy()
        for name, spec in guess.items():
            if name not in system.entities:
                raise RequestError(errors.UNKNOWN_ENTITY, f"initial_guess/{name}",
                                   f"unknown entity {name!r} (known: {', '.join(system.entities)})")
            entity = system.entities[name]
            set_joints(system, q, name, spec.get("joints", {}) or {}, f"initial_guess/{name}/joints")
            if entity.root_joint_id and spec.get("base"):
                idx = system.model.joints[entity.root_joint_id].idx_q
                q[idx:idx + 7] = pin.SE3ToXYZQUAT(pose_to_se3(spec["base"]))
        return clip_to_limits(system.model, q)

    def _goal(self, goal):
        if not goal:
            return None
        name = goal.get("object")
        entity = self.system.entities.get(name)
        if entity is None:
            raise RequestError(errors.UNKNOWN_ENTITY, "goal/object", f"unknown entity {name!r}")
        if entity.kind not in FLOATING_KINDS:
            raise RequestError(errors.UNKNOWN_ENTITY, "goal/object",
                               f"entity {name!r} is a {entity.kind}: only objects and floating robots move")
        return entity.root_joint_id, np.asarray(goal["position"], float)

    # --- numerics ------------------------------------------------------------------------------
    def _initial_point(self, kin, contacts, fixed):
        system = self.system
        layout = Layout(system.model.nv, contacts)
        x = np.zeros(layout.n)
        carried = sum(e.mass for e in system.entities.values() if e.root_joint_id)
        weight = carried * np.linalg.norm(system.model.gravity.linear)
        up = -system.model.gravity.linear / max(np.linalg.norm(system.model.gravity.linear), 1e-9)
        share = weight / (4.0 * max(len(contacts), 1))
        for contact in contacts:
            x[layout.location(contact.id)] = fixed.get(contact.id, _guess_location(kin, contact))
            # Each point starts carrying its share of the weight against gravity: upwards on B
            # when B is the free body (a pad under or holding an object), downwards when A is.
            a_is_free = bool(system.entities[contact.a.entity].root_joint_id) and \
                not system.entities[contact.b.entity].root_joint_id
            for k in range(4):
                x[layout.force(contact.id, k)] = (-share if a_is_free else share) * up
        return x

    def _seat_free_entities(self, q, contacts, fixed):
        """Warm start: put each free body (object, floating robot) on its first contact.

        The contact relation T_B^-1 T_A = L(x, y, theta) is solved for the free body's base, so
        the solver starts with that contact closed instead of a body floating beside the hand.
        """
        system = self.system
        seated = set()
        for contact in contacts:
            free = [s for s in (contact.a, contact.b)
                    if system.entities[s.entity].root_joint_id and s.entity not in seated]
            other = [s for s in (contact.a, contact.b) if s not in free]
            if len(free) != 1 or not other or system.entities[other[0].entity].root_joint_id \
                    and other[0].entity not in seated:
                continue
            kin = Kinematics(system, q, np.zeros(system.model.nv))
            location = fixed.get(contact.id, _guess_location(kin, contact))
            relation = pin.SE3(rot_z(location[2]) @ FLIP_X, np.array([location[0], location[1], 0.0]))
            moving = free[0]
            if moving is contact.b:
                target = kin.frame(contact.a.frame_id) * relation.inverse()
            else:
                target = kin.frame(contact.b.frame_id) * relation
            entity = system.entities[moving.entity]
            base = kin.joint_placements[entity.root_joint_id]
            surface_in_base = base.actInv(kin.frame(moving.frame_id))
            idx = system.model.joints[entity.root_joint_id].idx_q
            q = q.copy()
            q[idx:idx + 7] = pin.SE3ToXYZQUAT(target * surface_in_base.inverse())
            seated.add(moving.entity)
        return q

    def _near_pairs(self, kin, candidates, margin):
        return self._pair_distances.closer_than(kin, candidates, margin + ACTIVATION_DISTANCE)

    def _violated_pairs(self, nlp, candidates, active, margin):
        active = set(active)
        unconstrained = [p for p in candidates if p not in active]
        return self._pair_distances.closer_than(nlp.kin, unconstrained, margin - 1e-7)

    def _run_ipopt(self, nlp, x0, max_iterations, options, time_limit):
        problem = cyipopt.Problem(n=nlp.n, m=nlp.m, problem_obj=nlp, lb=nlp.lb, ub=nlp.ub,
                                  cl=nlp.cl, cu=nlp.cu)
        problem.add_option("print_level", int(options.get("print_level", 0)))
        problem.add_option("sb", "yes")
        if options["hessian"] == "limited-memory":
            problem.add_option("hessian_approximation", "limited-memory")
            # SR1 updates may be indefinite, which suits the non-convex contact constraints: on
            # the seed scenarios they converged in a third of the iterations BFGS needed.
            problem.add_option("limited_memory_update_type", "sr1")
            problem.add_option("limited_memory_max_history", 10)
            if cyipopt.IPOPT_VERSION >= (3, 14):
                # Solve the low-rank update as one extended augmented system rather than by
                # Sherman-Morrison, one linear solve per stored pair: 1.4x faster s2 plans.
                problem.add_option("limited_memory_aug_solver", "extended")
        else:
            problem.add_option("hessian_approximation", "exact")
        problem.add_option("max_iter", int(max_iterations))
        problem.add_option("max_cpu_time", float(time_limit))
        nlp.deadline = time.perf_counter() + time_limit  # wall clock, checked every iteration
        problem.add_option("tol", float(options["tolerance"]))
        problem.add_option("constr_viol_tol", FEASIBILITY_TOLERANCE / 10)
        # Quasi-Newton steps rarely drive the dual infeasibility below ~1e-3 on these problems;
        # stop instead once the point is feasible and the objective has stopped moving.
        problem.add_option("acceptable_tol", 1e-1)
        problem.add_option("acceptable_obj_change_tol", 1e-2)
        problem.add_option("acceptable_constr_viol_tol", FEASIBILITY_TOLERANCE / 10)
        problem.add_option("acceptable_iter", 3)
        problem.add_option("mu_strategy", "monotone")
        # MUMPS gets 10x its estimated workspace by default, allocated at every factorisation;
        # twice is plenty for these small systems (Ipopt grows it if ever short): 2 % faster
        # s2 postures, the same iterates.
        problem.add_option("mumps_mem_percent", 100)
        problem.add_option("fixed_variable_treatment", "make_parameter")
        problem.add_option("bound_push", 1e-6)
        problem.add_option("bound_frac", 1e-6)
        # The goal term can start in the thousands (a goal metres away, weight 100): scale the
        # objective to order one at the start so that it does not swamp the constraints.
        nlp.objective_scale = 1.0 / max(1.0, abs(nlp.objective(np.clip(x0, nlp.lb, nlp.ub))))
        obj_scale, x_scale, g_scale = nlp.scaling()
        problem.set_problem_scaling(obj_scale, x_scale, g_scale)
        problem.add_option("nlp_scaling_method", "user-scaling")
        x0 = np.clip(x0, nlp.lb, nlp.ub)
        x, info = problem.solve(x0)
        return np.asarray(x), info


def _guess_location(kin, contact):
    """The location that matches how the two surfaces sit at the initial configuration."""
    relative = kin.frame(contact.b.frame_id).actInv(kin.frame(contact.a.frame_id))
    room = np.maximum(contact.b.half_extents - contact.a.half_extents, 0.0)
    xy = np.clip(relative.translation[:2], -room, room)
    x_axis = relative.rotation[:, 0]
    return np.array([xy[0], xy[1], np.arctan2(x_axis[1], x_axis[0])])


def _recentre(nlp, x):
    """Re-express x around the solution's configuration (q_ref := q, dq := 0)."""
    x = x.copy()
    x[:nlp.layout.nv] = 0.0
    return x


def _status_of(code: int) -> str:
    if code in IPOPT_SOLVED:
        return "solved"
    if code in IPOPT_INFEASIBLE:
        return "infeasible"
    if code in IPOPT_ITERATIONS:
        return "iteration_limit"
    if code in IPOPT_TIME or code == IPOPT_USER_STOP:
        return "time_limit"
    return "solver_error"


def _text(message) -> str:
    return message.decode() if isinstance(message, bytes) else str(message)
