"""How one posture is solved: phases, restarts, collision rounds and stop rules.

PostureGenerator (generator.py) turns a request into a problem (contacts, fixed locations, goal,
candidate collision pairs, options) and a starting configuration; this strategy runs Ipopt on
PostureNLPs (nlp.py) until it has a verdict:

1. Feasibility phase (`_find_feasible`): the objective is only the small regularisation, the
   Hessian a limited-memory SR1 update; Ipopt stops at the first iterate that satisfies every
   constraint (PostureNLP.stop_when_feasible), after max_iterations (150), or, if a request
   sets stall_iterations (off by default), when the constraint violation stalls. Starts: the
   request's guess, then (restarts, 8) the scenario's initial guess and the request's guess
   perturbed (PERTURBATION, half the budget each, seeded by options.seed), until one reaches a
   valid point. The verdict comes from why each start ended (verdict.py): infeasible only when
   Ipopt reported local infeasibility from every start, not_found when limits ended them,
   time_limit when the time ran out.
2. Objective phase (`solve`): the full objective (goal distance, torques, regularisation) from
   the feasible point, recentred (q_ref := q), with Newton steps on the exact Hessian (the
   compiled model's, or the Python one), adaptive barrier updates, warm-started from phase 1's
   multipliers (WARM_START), until Ipopt's convergence test holds: a local optimum.
   optimization_iterations (300) is a safety net. The best feasible iterate Ipopt passes is kept
   (keep_best), so a run that stops early still returns a valid, improved posture; when it finds
   none, phase 1's posture is reported with the full objective (`_reevaluate`).
   Newton steps that do not settle within the budget (on sticks near the arms' torque limits
   they can leave the feasible region and wander, violations of 1e2, for all 300 iterations)
   are followed by quasi-Newton steps (`_settle`: SR1, SETTLE_ITERATIONS) from the best valid
   point Newton's reached, or phase 1's; the better posture of the two is kept. (A request whose
   options.hessian is limited-memory has no Newton phase to settle.)
3. Collision rounds (`_solve_phase`, in both phases): only pairs within ACTIVATION_DISTANCE of
   their margin are constraints; after a run, pairs that came closer than the margin are added
   (with the newly near ones) and Ipopt runs again from that point, MAX_COLLISION_ROUNDS at most.
   In the objective phase such a round has COLLIDING_ROUND_BUDGET iterations, and when it
   ends without a valid point or without converging, the phase restarts once from its (valid)
   start with the enlarged pair set and the whole budget.
4. Stop rules: Ipopt's tol (options.tolerance), the quasi-Newton phase's loose acceptable_*
   rules (QUASI_NEWTON), the iteration budgets, and the deadline of options.time_limit_s in the
   solving thread's CPU time, checked every iteration. options.hessian, when a request sets it,
   replaces the per-phase choice (PHASE_HESSIANS) for both phases (phase_options).
"""
import time

import cyipopt
import numpy as np

from . import verdict
from .nlp import FEASIBILITY_TOLERANCE
from .system import clip_to_limits
from .verdict import Attempt

DEFAULT_REGULARIZATION = 1e-3   # weight of the regularisation, the feasibility phase's objective
ACTIVATION_DISTANCE = 0.15
# options.stall_iterations (off by default): the feasibility phase may give up when its
# violation has not halved within this many iterations. It was on (20) until bench_verdicts
# showed it refusing feasible postures that the same budget solves: 12 of 30 random guesses on
# S2 {C2,C3}, a stick picked up from a table. Unreachable contact sets, whose plateau it was meant
# to cut short, are refused by the reach bounds before Ipopt runs.
MAX_COLLISION_ROUNDS = 4
# Perturbed starts (options.restarts beyond the scenario's guess): each actuated joint of the
# request's guess moved uniformly within this fraction of its range, from a fixed seed per start
# (options.seed) so that a request always gets the same answer. A perturbed start gets half the
# iteration budget: in bench_verdicts the ones that succeeded where the guesses failed (sticks
# near the arms' torque limits) found a valid point within 41 to 63 iterations, and more starts
# found what more iterations did not. Eight (the scenario's guess and seven perturbed): with six,
# S2's {C3} holding a 25 kg stick (warm-started from {C2,C3}) was refused, and its seventh
# perturbed guess finds it in 21 iterations; bench_verdicts 321/321 verified with eight. Only a
# refused solve pays for them (two more starts): plans of S1, S2, S3 and the table pick-up are
# the same, their times 0.88 to 1.17x (noise; bench/results/restarts8_plan_*.json).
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


class SolveStrategy:
    """The phases of one System's solves. nlp(problem, q_ref, weights, active) builds a
    PostureNLP, starting_point(q, problem) gives (q, x, active) for a starting configuration."""

    def __init__(self, system, pair_distances, nlp, starting_point):
        self.system, self._pair_distances = system, pair_distances
        self.nlp, self.starting_point = nlp, starting_point

    def solve(self, problem, q_ref, weights):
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
                                   phase1.active, weights, keep_best=True,
                                   duals=phase1.info if WARM_START else None)
        if (not phase2.converged and SETTLE_ITERATIONS
                and phase_hessian("objective", options) == "exact"):
            phase2 = self._settle(problem, phase1, phase2, weights)
        final = phase2 if phase2.feasible else self._reevaluate(problem, phase1, weights)
        final.iterations += phase1.iterations
        final.attempts = phase1.attempts
        return final

    def _settle(self, problem, phase1, newton, weights):
        """Quasi-Newton steps from where Newton's did not settle (its best valid iterate, or
        phase 1's posture): on postures near the arms' torque limits, the exact Hessian's
        full steps can leave the feasible region and wander there for the whole budget. The
        better posture of the two runs is kept (the objective's goal and torque terms)."""
        base = newton if newton.feasible else phase1
        budget, problem.max_iterations = problem.max_iterations, SETTLE_ITERATIONS
        settled = self._solve_phase(problem, base.nlp.kin.q, _recentre(base.nlp, base.x),
                                    base.active, weights, keep_best=True, hessian_phase="settle")
        problem.max_iterations = budget
        iterations = newton.iterations + settled.iterations
        better = settled.feasible and (not newton.feasible
                                       or _physical_objective(settled) < _physical_objective(newton))
        chosen = settled if better else newton
        chosen.iterations = iterations
        chosen.nlp.evaluate_again(chosen.x)
        return chosen

    def _find_feasible(self, problem, q_ref, weights, restarts):
        """Phase 1 from each start in turn until one reaches a valid point; the verdict comes
        from why each start ended (verdict.py)."""
        phase, attempts = None, []
        budget = problem.max_iterations
        for label, start in self._starts(q_ref, restarts, int(problem.options["seed"])):
            perturbed = label.startswith("perturbed")
            problem.max_iterations = max(1, int(budget * PERTURBED_BUDGET)) if perturbed else budget
            attempt = self._solve_phase(problem, *self.starting_point(start, problem),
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

    def _solve_phase(self, problem, q_ref, x, active, weights, keep_best=False, first_feasible=False,
                     duals=None, hessian_phase=None):
        """Ipopt on the posture NLP, adding collision pairs found too close, until none is."""
        outcome = _Phase()
        start, restarted = (q_ref, x), False
        for round_index in range(MAX_COLLISION_ROUNDS):
            nlp = self.nlp(problem, q_ref, weights, active)
            nlp.keep_best = keep_best or first_feasible
            nlp.stop_when_feasible = first_feasible
            nlp.stall_window = problem.stall_iterations if first_feasible else None
            remaining = problem.deadline - time.thread_time()
            if remaining <= 0:
                outcome.status, outcome.stopped_by = "time_limit", verdict.TIME
                if outcome.nlp is None:  # out of time before the first run: report the start
                    outcome.nlp, outcome.x, outcome.active = nlp, x, active
                break
            budget = problem.max_iterations
            if keep_best and round_index > 0 and not restarted:
                budget = min(budget, COLLIDING_ROUND_BUDGET)
            x, info = self._run_ipopt(nlp, x, budget, problem.options, remaining,
                                      hessian_phase or ("feasibility" if first_feasible
                                                        else "objective"),
                                      duals if round_index == 0 else None)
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
            capped_out = budget < problem.max_iterations and info["status"] in IPOPT_ITERATIONS
            if (not feasible or capped_out) and keep_best and round_index > 0 and not restarted:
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
                            | set(self.near_pairs(nlp.kin, problem.candidates, problem.margin)))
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
        nlp = self.nlp(problem, phase.nlp.kin.q, weights, phase.active)
        outcome = _Phase()
        outcome.nlp, outcome.x, outcome.active = nlp, _recentre(phase.nlp, phase.x), phase.active
        outcome.status, outcome.info, outcome.converged = "solved", phase.info, False
        outcome.violation = nlp.max_violation(outcome.x)
        outcome.feasible = True
        return outcome

    def near_pairs(self, kin, candidates, margin):
        return self._pair_distances.closer_than(kin, candidates, margin + ACTIVATION_DISTANCE)

    def _violated_pairs(self, nlp, candidates, active, margin):
        active = set(active)
        unconstrained = [p for p in candidates if p not in active]
        return self._pair_distances.closer_than(nlp.kin, unconstrained, margin - 1e-7)

    def _run_ipopt(self, nlp, x0, max_iterations, options, time_limit, phase, duals=None):
        problem = cyipopt.Problem(n=nlp.n, m=nlp.m, problem_obj=nlp, lb=nlp.lb, ub=nlp.ub,
                                  cl=nlp.cl, cu=nlp.cu)
        problem.add_option("print_level", int(options.get("print_level", 0)))
        problem.add_option("sb", "yes")
        ipopt_options = phase_options(phase, options)
        if ipopt_options.get("limited_memory_update_type") == "sr1" and \
                equalities_rank_deficient(nlp, x0):
            ipopt_options["limited_memory_update_type"] = "bfgs"   # see SR1_NEEDS_FULL_RANK
        for name, value in ipopt_options.items():
            problem.add_option(name, value)
        problem.add_option("max_iter", int(max_iterations))
        # Our intermediate callback enforces the limit on this thread's CPU time; Ipopt's own
        # (CPU time of the whole process, other threads included) is only a backstop.
        problem.add_option("max_cpu_time", 2.0 * float(time_limit) + 1.0)
        nlp.deadline = time.thread_time() + time_limit  # CPU time, checked every iteration
        problem.add_option("tol", float(options["tolerance"]))
        problem.add_option("constr_viol_tol", FEASIBILITY_TOLERANCE / 10)
        problem.add_option("acceptable_constr_viol_tol", FEASIBILITY_TOLERANCE / 10)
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
        if duals is not None and len(duals.get("mult_g", ())) == nlp.m:
            for name, value in WARM_START_OPTIONS.items():
                problem.add_option(name, value)
            x, info = problem.solve(x0, lagrange=duals["mult_g"], zl=duals["mult_x_L"],
                                    zu=duals["mult_x_U"])
        else:
            x, info = problem.solve(x0)
        return np.asarray(x), info


# Quasi-Newton steps rarely drive the dual infeasibility below ~1e-3 on these problems; stop
# instead once the point is feasible and the objective has stopped moving.
QUASI_NEWTON = {
    "hessian_approximation": "limited-memory",
    # SR1 updates may be indefinite, which suits the non-convex contact constraints: on the seed
    # scenarios they converged in a third of the iterations BFGS needed.
    "limited_memory_update_type": "sr1", "limited_memory_max_history": 10,
    "acceptable_tol": 1e-1, "acceptable_obj_change_tol": 1e-2, "acceptable_iter": 3,
    "mu_strategy": "monotone"}
if cyipopt.IPOPT_VERSION >= (3, 14):
    # Solve the low-rank update as one extended augmented system rather than by Sherman-Morrison,
    # one linear solve per stored pair: 1.4x faster s2 plans.
    QUASI_NEWTON["limited_memory_aug_solver"] = "extended"
# SR1_NEEDS_FULL_RANK: Ipopt's SR1 update undoes its previous update when the step needed an
# inertia correction (info_regu_x > 0), and restores a backup that the first update of a run has
# not stored yet (IpLimMemQuasiNewtonUpdater.cpp, 3.14.19 as in master): the history count is
# whatever the allocator left there, typically the previous run's full count, and the process
# crashed in ShiftMultiVector (table_pickup's {C0, C2} from its root, with 16 independent of 18
# equality rows). The first step's matrix has the right inertia unless the equality rows'
# Jacobian is rank-deficient (B0 is a positive multiple of the identity, inequality rows have
# their slacks), so such starts run BFGS, which stores its backup before it restores one.
# Later SR1 updates restore a backup stored by an earlier one, which is sound.
RANK_TOLERANCE = 1e-7   # smallest singular value / largest, of the equality rows' Jacobian


def equalities_rank_deficient(nlp, x0) -> bool:
    """Whether the equality rows' Jacobian at x0, over the free variables, lacks full row rank
    (numerically: RANK_TOLERANCE)."""
    equal = nlp.cl == nlp.cu
    if not equal.any():
        return False
    rows, cols = nlp.jacobianstructure()
    jacobian = np.zeros((nlp.m, nlp.n))
    jacobian[rows, cols] = nlp.jacobian(np.clip(x0, nlp.lb, nlp.ub))
    block = jacobian[np.ix_(equal, nlp.lb < nlp.ub)]
    if block.shape[0] > block.shape[1]:
        return True
    singular = np.linalg.svd(block, compute_uv=False)
    return singular[-1] <= RANK_TOLERANCE * max(singular[0], 1e-300)


# Newton steps on the exact Hessian converge: Ipopt's own stop rules (tol, and its defaults for
# "acceptable") end the objective phase at a local optimum. Adaptive barrier updates: the phase
# starts at a feasible point, where the monotone rule spends tens of iterations lowering mu.
NEWTON = {"hessian_approximation": "exact", "mu_strategy": "adaptive"}
# The objective phase's first run starts from phase 1's multipliers (Ipopt's warm start): 5 %
# fewer objective-phase iterations over bench_posture's problems, objectives unchanged.
WARM_START = True
# An objective-phase round that starts from a colliding optimum (pairs added) gets this many
# iterations before the restart from the phase's valid start: Newton steps from there either
# clear the new pairs and converge within tens of iterations or not at all (s2's {C3} took the
# whole 300 budget without a valid point, then 52 from the start). A capped round that runs
# out restarts too, even with a valid point: that point is not an optimum.
COLLIDING_ROUND_BUDGET = 60
WARM_START_OPTIONS = {"warm_start_init_point": "yes", "warm_start_bound_push": 1e-6,
                      "warm_start_mult_bound_push": 1e-6}
PHASE_HESSIANS = {"feasibility": "limited-memory", "objective": "exact", "settle": "limited-memory"}
# Quasi-Newton iterations after a Newton objective phase that did not converge (0: none). Over
# bench_posture_quality's 133 problems 4 such phases (3 %): 2 better objectives (0.72x, 0.82x),
# 2 the same; s2's 20 kg {C4}: the stick 0.04 m from its goal instead of 0.59 m (test_posture_
# solutions), whose unconverged phase had ended a plan no_plan.
SETTLE_ITERATIONS = 150


def phase_hessian(phase, options) -> str:
    """The second derivatives of one phase's runs: options.hessian for both phases if the
    request sets it, else the strategy's choice per phase (PHASE_HESSIANS); the settling runs
    are quasi-Newton whatever the request says (they follow a Newton phase)."""
    if phase == "settle":
        return PHASE_HESSIANS[phase]
    return options.get("hessian") or PHASE_HESSIANS[phase]


def phase_options(phase, options):
    """Ipopt's options of one phase's runs (phase_hessian)."""
    return dict(QUASI_NEWTON if phase_hessian(phase, options) == "limited-memory" else NEWTON)


def _physical_objective(phase) -> float:
    """The objective's goal and torque terms at the phase's point (the regularisation is
    measured from each run's own reference configuration, so it does not compare)."""
    nlp = phase.nlp
    nlp.objective(phase.x)
    return nlp.w_object * nlp.terms["object_distance"] + nlp.w_torque * nlp.terms["torque"]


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


