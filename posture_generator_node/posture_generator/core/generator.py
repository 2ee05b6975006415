"""PostureGenerator: one request in, one verified posture result out."""
import time

import numpy as np
import pinocchio as pin

from . import compiled as compiled_models
from . import errors
from .active import FIXED, IDLE_MODES, VARIABLES, ActiveEntities, IdleEntities, SubSystems, compose
from .constraints import Layout, PairDistances
from .errors import RequestError
from .kinematics import Kinematics
from .nlp import PostureNLP
from .reach import ReachBounds
from .result import build_result
from .spatial import FLIP_X, pose_to_se3, rot_z
from .strategy import MAX_COLLISION_ROUNDS, SolveStrategy, _Phase, _Problem
from .system import FLOATING_KINDS, clip_to_limits, set_joints
from . import verdict

DEFAULT_OPTIONS = {"max_iterations": 150, "optimization_iterations": 300, "restarts": 8, "time_limit_s": 10.0, "tolerance": 1e-6,
                   "collision_margin": None, "hessian": None, "stall_iterations": 0,
                   "reach_check": True, "seed": 0, "idle_entities": FIXED}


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
        # set by compiled_model(wait=True): the sub-systems' solves then wait for theirs too
        self.wait_for_compiled = False
        self._strategy = SolveStrategy(system, self._pair_distances, self._nlp,
                                       self._starting_point)
        # postures are solved in sub-systems of the entities they move (core/active.py), each
        # with a PostureGenerator of its own (its compiled model, its strategy)
        self._idle = IdleEntities(system)
        self._active = ActiveEntities(system, self._reach, self._idle)
        self._subsystems = SubSystems(system, lambda sub: PostureGenerator(
            sub, compiled=self._models, compile_after=self._compile_after))

    def compiled_model(self, wait: bool = False):
        """The System's compiled model (None while it is being built, or without a compiler:
        the Python callbacks serve meanwhile). wait: block until the build has finished, and
        from now on until those of the sub-systems postures are solved in have (core/active.py)."""
        self.wait_for_compiled = self.wait_for_compiled or wait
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
        # the scenario's solver_options (a humanoid's larger budget) under the request's own
        options = {**DEFAULT_OPTIONS, **system.scenario.get("solver_options", {}),
                   **request.get("options", {})}
        if options["idle_entities"] not in IDLE_MODES:
            raise RequestError(errors.SCHEMA_VIOLATION, "options/idle_entities",
                               f"must be one of {', '.join(IDLE_MODES)}")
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
        problem = _Problem(contacts, fixed, goal, [], margin, options, deadline)
        unreachable = self._reach.unreachable(contacts) if options["reach_check"] else None
        if unreachable:
            problem.candidates = system.collision_pairs(contacts, margin)
            final, sub = self._unreachable(problem, q_ref, weights), None
        else:
            final, sub = self._solve_in_place(problem, q_ref, weights, request)
        solver = self._solver_report(final, sub, started)
        if unreachable:
            solver["unreachable"] = unreachable
        if sub is None:
            result = build_result(system, request, final.nlp, final.x, final.status, solver,
                                  goal, margin)
        else:
            result = compose(build_result(sub.system, request, final.nlp, final.x, final.status,
                                          solver, final.nlp.goal, margin),
                             system, sub, self._idle, q_ref, goal)
        result["message"] = self._message(final, options, unreachable)
        result["solver"]["time_s"] = time.perf_counter() - started   # the whole call, result included
        return result

    def _solve_in_place(self, problem, q_ref, weights, request):
        """(outcome, SubSystem or None): the posture solved in the sub-system of the entities it
        moves, or in this System when they are all of its movable ones (the same NLP, without
        a second compiled model) or when options.idle_entities asks for every entity."""
        if problem.options["idle_entities"] == VARIABLES:
            return self.solve_problem(problem, q_ref, weights), None
        active, placements = self._active.of(problem.contacts, q_ref, problem.margin,
                                             self._leaving(request))
        if active.issuperset(self._active.movable):
            return self.solve_problem(problem, q_ref, weights), None
        sub, solver = self._subsystems.get(active)
        sub.place_obstacles(placements)
        solver.wait_for_compiled = self.wait_for_compiled
        return solver.solve_problem(self._inner(problem, sub), sub.to_sub(q_ref), weights), sub

    def _solver_report(self, final, sub, started) -> dict:
        """The result's `solver` part (time_s is replaced once the result is built)."""
        entities = self.system.entities
        return {"iterations": int(final.iterations), "time_s": time.perf_counter() - started,
                "max_constraint_violation": final.violation,
                "ipopt_status": int(final.info["status"]),
                "ipopt_message": _text(final.info["status_msg"]),
                "optimal": bool(final.status == "solved" and final.converged),
                "collision_pairs_checked": len(final.candidates),
                "collision_pairs_constrained": len(final.active),
                "derivatives": final.solved_by.derivatives(),
                "variables": [n for n in (sub.entities if sub else entities)
                              if entities[n].kind != "environment"],
                "nlp_variables": int(final.nlp.n), "nlp_constraints": int(len(final.nlp.cl)),
                "attempts": [a.as_dict() for a in final.attempts]}

    def solve_problem(self, problem, q_ref, weights):
        """The strategy on a problem of this System (its candidate pairs filled in here);
        the outcome records them as `candidates` and this generator as `solved_by`."""
        self._solves += 1
        if self._solves >= self._compile_after:
            self.compiled_model(wait=self.wait_for_compiled)
        problem.candidates = self.system.collision_pairs(problem.contacts, problem.margin)
        final = self._strategy.solve(problem, q_ref, weights)
        final.candidates, final.solved_by = problem.candidates, self
        return final

    def _inner(self, problem, sub):
        """The problem in a sub-system's terms (its contacts; the goal, if its object is one
        of the sub-system's, translated)."""
        goal = problem.goal
        if goal is not None:
            name = next(n for n, e in self.system.entities.items() if e.root_joint_id == goal[0])
            goal = ((sub.system.entities[name].root_joint_id, goal[1] - sub.offset)
                    if name in sub.entities else None)
        return _Problem([sub.system.contacts[c.id] for c in problem.contacts], problem.fixed,
                        goal, [], problem.margin, problem.options, problem.deadline)

    def _leaving(self, request) -> set:
        """Entities the contacts of the motion's start posture touch (a robot that breaks a
        contact moves away from it)."""
        start = ((request.get("motion") or {}).get("from") or {}).get("contacts") or []
        contacts = self.system.contacts
        ids = [c.get("id") for c in start if isinstance(c, dict)]
        return {s.entity for cid in ids if cid in contacts
                for s in (contacts[cid].a, contacts[cid].b)}

    @staticmethod
    def _message(final, options, unreachable):
        if final.status == verdict.SOLVED:
            return ""
        if unreachable:
            return verdict.unreachable_message(unreachable)
        return verdict.message(final.status, final.attempts, options,
                               verdict.worst_violation(final.nlp, final.x), MAX_COLLISION_ROUNDS)

    def _unreachable(self, problem, q_ref, weights):
        """The reach bounds' unreachable verdict, described at the starting point (Ipopt not run)."""
        q, x, active = self._starting_point(q_ref, problem)
        outcome = _Phase()
        # evaluated once, in Python: the compiled model's sparsity structures cost more than
        # that evaluation (19 -> 11 ms a verdict in chain(8)'s scene, 91 verdicts a plan)
        outcome.nlp = self._nlp(problem, q, weights, active, compiled=False)
        outcome.x, outcome.active, outcome.status = x, active, verdict.UNREACHABLE
        outcome.info = {"status": -199, "status_msg": b"not run: the contacts are out of reach"}
        outcome.violation = outcome.nlp.max_violation(x)
        outcome.candidates, outcome.solved_by = problem.candidates, self
        return outcome

    def _starting_point(self, q, problem):
        """(q, x, active pairs) of a starting configuration: free bodies seated on their first
        contact, forces sharing the carried weight, the pairs near at q constrained."""
        q = self._seat_free_entities(q, problem.contacts, problem.fixed)
        kin = Kinematics(self.system, q, np.zeros(self.system.model.nv))
        return (q, self._initial_point(kin, problem.contacts, problem.fixed),
                self._strategy.near_pairs(kin, problem.candidates, problem.margin))

    def _nlp(self, problem, q_ref, weights, active, compiled=True):
        return PostureNLP(self.system, problem.contacts, q_ref, problem.fixed, problem.goal, weights,
                          active, problem.margin, compiled=self._compiled if compiled else None)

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

def _guess_location(kin, contact):
    """The location that matches how the two surfaces sit at the initial configuration."""
    relative = kin.frame(contact.b.frame_id).actInv(kin.frame(contact.a.frame_id))
    room = np.maximum(contact.b.half_extents - contact.a.half_extents, 0.0)
    xy = np.clip(relative.translation[:2], -room, room)
    x_axis = relative.rotation[:, 0]
    return np.array([xy[0], xy[1], np.arctan2(x_axis[1], x_axis[0])])


def _text(message) -> str:
    return message.decode() if isinstance(message, bytes) else str(message)
