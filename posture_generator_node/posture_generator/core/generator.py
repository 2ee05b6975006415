"""PostureGenerator: one request in, one verified posture result out."""
import time

import cyipopt
import numpy as np
import pinocchio as pin

from . import errors
from .constraints import Layout, PairDistances
from .errors import RequestError
from .kinematics import Kinematics
from .nlp import FEASIBILITY_TOLERANCE, PostureNLP
from .reach import ReachBounds
from .result import build_result
from .spatial import FLIP_X, pose_to_se3, rot_z
from .system import FLOATING_KINDS, clip_to_limits, set_joints
from . import verdict
from .verdict import Attempt

DEFAULT_REGULARIZATION = 1e-3
DEFAULT_OPTIONS = {"max_iterations": 150, "optimization_iterations": 60, "restarts": 6, "time_limit_s": 10.0, "tolerance": 1e-6,
                   "collision_margin": None, "hessian": "limited-memory", "stall_iterations": 0,
                   "reach_check": True, "seed": 0}
ACTIVATION_DISTANCE = 0.15
# options.stall_iterations (off by default): the feasibility phase may give up when its
# violation has not halved within this many iterations. It was on (20) until bench_verdicts
# showed it refusing feasible postures that the same budget solves: 12 of 30 random guesses on
# S2 {C2,C3}, a stick picked up from a table. Unreachable contact sets, whose plateau it was meant
# to cut short, are now refused by the reach bounds before Ipopt runs.
MAX_COLLISION_ROUNDS = 4
# Perturbed starts (options.restarts beyond the scenario's guess): each actuated joint of the
# request's guess moved uniformly within this fraction of its range, from a fixed seed per start
# (options.seed) so that a request always gets the same answer. A perturbed start gets half the
# iteration budget: in bench_verdicts the ones that succeeded where the guesses failed (sticks
# near the arms' torque limits) found a valid point within 41 to 63 iterations, and more starts
# found what more iterations did not.
PERTURBATION = 0.25
PERTURBED_BUDGET = 0.5

IPOPT_SOLVED = (0, 1)
IPOPT_INFEASIBLE = (2, 3, 4, -2)
IPOPT_ITERATIONS = (-1,)
IPOPT_TIME = (-4, -5)
IPOPT_USER_STOP = 5  # our intermediate callback stops at the CPU-time deadline


class _Problem:
    """What stays the same across the phases and collision rounds of one solve."""

    def __init__(self, contacts, fixed, goal, candidates, margin, options, deadline):
        self.contacts, self.fixed, self.goal = contacts, fixed, goal
        self.candidates, self.margin, self.options, self.deadline = candidates, margin, options, deadline
        self.max_iterations = int(options["max_iterations"])
        self.stall_iterations = int(options["stall_iterations"] or 0)


class _Phase:
    """The outcome of one phase: its last NLP, point, status and bookkeeping."""

    def __init__(self):
        self.nlp, self.x, self.active = None, None, []
        self.status, self.converged, self.feasible = "solver_error", False, False
        self.iterations, self.violation = 0, float("inf")
        self.info = {"status": -199, "status_msg": b"not run"}
        self.stopped_by = verdict.IPOPT_ERROR   # why it ended without a valid point
        self.attempts = []                      # the feasibility phase's starts (Attempt)


class PostureGenerator:
    """Solves postures of one System; the System (models, geometry) is built once and reused."""

    def __init__(self, system):
        self.system = system
        self._pair_distances = PairDistances(system)
        self._reach = ReachBounds(system)

    def solve(self, request: dict) -> dict:
        system = self.system
        contact_ids = list(request.get("contacts", []))
        system.check_posture(contact_ids, "contacts")
        contacts = [system.contacts[c] for c in contact_ids]
        # the scenario's solver_options (a humanoid's larger budget) under the request's own
        options = {**DEFAULT_OPTIONS, **system.scenario.get("solver_options", {}),
                   **request.get("options", {})}
        margin = options["collision_margin"]
        margin = system.margin if margin is None else float(margin)
        fixed = self._fixed_locations(request.get("fixed_locations", {}), contact_ids)
        q_ref = self._initial_configuration(request.get("initial_guess", {}))
        goal = self._goal(request.get("goal", system.scenario.get("goal")))
        weights = {**system.scenario.get("weights", {}), **request.get("weights", {})}

        started = time.perf_counter()
        # The time limit counts this thread's CPU time: a loaded or paused machine slows a solve
        # down but does not change its verdict.
        deadline = time.thread_time() + float(options["time_limit_s"])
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
                  "attempts": [a.as_dict() for a in final.attempts]}
        if unreachable:
            solver["unreachable"] = unreachable
        result = build_result(system, request, final.nlp, final.x, final.status, solver, goal, margin)
        result["message"] = self._message(final, options, unreachable)
        result["solver"]["time_s"] = time.perf_counter() - started   # the whole call, result included
        return result

    @staticmethod
    def _message(final, options, unreachable):
        if final.status == verdict.SOLVED:
            return ""
        if unreachable:
            return verdict.unreachable_message(unreachable)
        return verdict.message(final.status, final.attempts, options,
                               verdict.worst_violation(final.nlp, final.x), MAX_COLLISION_ROUNDS)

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
        final.attempts = phase1.attempts
        return final

    def _unreachable(self, problem, q_ref, weights):
        """The reach bounds' infeasible verdict, described at the starting point (Ipopt not run)."""
        q, x, active = self._starting_point(q_ref, problem.contacts, problem.fixed,
                                            problem.candidates, problem.margin)
        outcome = _Phase()
        outcome.nlp = PostureNLP(self.system, problem.contacts, q, problem.fixed, problem.goal,
                                 weights, active, problem.margin)
        outcome.x, outcome.active, outcome.status = x, active, verdict.UNREACHABLE
        outcome.info = {"status": -199, "status_msg": b"not run: the contacts are out of reach"}
        outcome.violation = outcome.nlp.max_violation(x)
        return outcome

    def _find_feasible(self, problem, q_ref, weights, restarts):
        """Phase 1 from each start in turn until one reaches a valid point; the verdict comes
        from why each start ended (verdict.py)."""
        phase, attempts = None, []
        budget = problem.max_iterations
        for label, start in self._starts(q_ref, restarts, int(problem.options["seed"])):
            perturbed = label.startswith("perturbed")
            problem.max_iterations = max(1, int(budget * PERTURBED_BUDGET)) if perturbed else budget
            attempt = self._solve_phase(problem, *self._starting_point(
                start, problem.contacts, problem.fixed, problem.candidates, problem.margin),
                weights, first_feasible=True)
            if phase is not None:
                attempt.iterations += phase.iterations
            phase = attempt
            attempts.append(Attempt(label, verdict.FEASIBLE if attempt.feasible
                                    else attempt.stopped_by, attempt.iterations
                                    - sum(a.iterations for a in attempts), attempt.violation,
                                    int(attempt.info["status"]), problem.max_iterations))
            if attempt.feasible or attempt.stopped_by == verdict.TIME:
                break
        problem.max_iterations = budget
        phase.attempts = attempts
        phase.status = verdict.status_of(attempts)
        return phase

    def _starts(self, q_ref, restarts, seed=0):
        """(label, configuration): the request's guess, then the scenario's own guess, then the
        request's guess perturbed, until `restarts` further starts have been given."""
        yield "request's guess", q_ref
        given = 0
        if restarts > 0 and not np.allclose(q_ref, self.system.q_default):
            given += 1
            yield "scenario's guess", self.system.q_default
        for k in range(restarts - given):
            yield f"perturbed guess {k + 1}", self._perturbed(q_ref, seed=(seed, k + 1))

    def _perturbed(self, q, seed):
        model, system = self.system.model, self.system
        rng = np.random.default_rng(seed)
        q = q.copy()
        for entity in system.entities.values():
            for _, joint_id in entity.actuated_joints:
                idx = model.joints[joint_id].idx_q
                low, high = model.lowerPositionLimit[idx], model.upperPositionLimit[idx]
                q[idx] += PERTURBATION * (high - low) * rng.uniform(-1.0, 1.0)
        return clip_to_limits(model, q)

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
            nlp = PostureNLP(system, problem.contacts, q_ref, problem.fixed, problem.goal, weights,
                             active, problem.margin)
            nlp.keep_best = keep_best or first_feasible
            nlp.stop_when_feasible = first_feasible
            nlp.stall_window = problem.stall_iterations if first_feasible else None
            remaining = problem.deadline - time.thread_time()
            if remaining <= 0:
                outcome.status, outcome.stopped_by = "time_limit", verdict.TIME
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
            if not feasible:
                outcome.stopped_by = verdict.stop_reason(
                    int(info["status"]), nlp.stalled, time.thread_time() >= problem.deadline)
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
            outcome.stopped_by = verdict.COLLISION_ROUNDS
        if outcome.nlp is not None:
            outcome.violation = outcome.nlp.max_violation(outcome.x)
        outcome.feasible = outcome.status == "solved"
        return outcome

    def _reevaluate(self, problem, phase, weights):
        """Phase 1's posture described with the full objective (when phase 2 found nothing better)."""
        nlp = PostureNLP(self.system, problem.contacts, phase.nlp.kin.q, problem.fixed, problem.goal,
                         weights, phase.active, problem.margin)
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
        # Our intermediate callback enforces the limit on this thread's CPU time; Ipopt's own
        # (CPU time of the whole process, other threads included) is only a backstop.
        problem.add_option("max_cpu_time", 2.0 * float(time_limit) + 1.0)
        nlp.deadline = time.thread_time() + time_limit  # CPU time, checked every iteration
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
