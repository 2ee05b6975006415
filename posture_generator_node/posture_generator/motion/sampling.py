"""Sampling on the held contacts' constraint manifold with OMPL (ProjectedStateSpace).

Used when the direct path of a transition's main segment fails. The ambient space is a real
vector: every actuated joint, then for every free body its position and a rotation vector
relative to its orientation at the segment's start (R = R0 exp(w)), bounded by the joint limits
and by a box around the free bodies' two positions. The constraint is the held contacts'
residual (held.py) with its Jacobian from Pinocchio's, mapped to the ambient coordinates; OMPL
projects samples and steps onto it (Newton) and RRT-Connect connects start and goal, the
validity checker asking for the joint limits, the collision margin and a feasible force LP.
The path OMPL returns is shortened (its path simplifier), then every gap of it is rebuilt and
checked exactly as a direct segment is (path.py): projected waypoints, swept collision
certificate, force LP at each waypoint. OMPL's own checks only guide the search.

Measured with the ompl 2.0.1 wheel: its nanobind bindings accept a Python subclass of
ob.Constraint (function and jacobian overridden), ProjectedStateSpace and
ConstrainedSpaceInformation build and plan with it (a point on a sphere through a slot: found
in 10 ms, every state on the sphere to 1e-4). OMPL is imported only when sampling is needed.
"""
import time

import numpy as np
import pinocchio as pin

from . import profile
from .carry import Carried
from .frames import Frames
from .options import now
from .path import WAYPOINT_SLACK, Rules, SegmentFailed

POSITION_ROOM = 0.6     # m: the free bodies' box reaches this far beyond both of their positions
PROJECTION_TOLERANCE = 1e-6
CHECK_RESOLUTION = 0.008   # of the space's extent (0.004 found the same paths on S1 and S2 with
                           # 1.6 times the validity calls: the rebuild checks the gaps anyway)
CLEARANCE = 0.003       # m beyond the margin that OMPL's states keep (validity below)
ATTEMPTS = 3            # searches per motion, while its budget lasts
SEARCH_SHARE = 0.7      # of an attempt's share of the budget: the search (the rest: the rebuild)
SHORTCUT_ROUNDS = 8
SHORTCUT_STEPS = 20
SHORTCUT_SHARE = 0.15   # of an attempt's share of the budget, at most, for shortcutting
DELTA = 0.05            # OMPL's step along the manifold (ambient units: rad, m)
WALL_FACTOR = 10.0      # a search's wall-clock limit: this times its CPU-time budget (+1 s)


_SEEDED = False
SEED = 16


def _quiet_and_seeded():
    """OMPL without its log lines, and with a fixed seed (set once per process, before its
    first random number): a process plans the same motions from the same requests."""
    global _SEEDED
    from ompl import util as ou
    if hasattr(ou, "setLogLevel"):
        ou.setLogLevel(ou.LOG_NONE)
    if not _SEEDED:
        ou.RNG.setSeed(SEED)
        _SEEDED = True


class _Coordinates:
    """Ambient vector <-> configuration, and the tangent map of the ambient coordinates."""

    def __init__(self, system, q_ref):
        model = system.model
        self.system, self.q_ref = system, q_ref.copy()
        self.actuated_q = np.array([model.joints[j].idx_q for e in system.entities.values()
                                    for _, j in e.actuated_joints], int)
        self.actuated_v = np.array([model.joints[j].idx_v for e in system.entities.values()
                                    for _, j in e.actuated_joints], int)
        self.free = []   # (idx_q, idx_v, reference rotation)
        for entity in system.entities.values():
            if entity.root_joint_id:
                joint = model.joints[entity.root_joint_id]
                placement = pin.XYZQUATToSE3(q_ref[joint.idx_q:joint.idx_q + 7])
                self.free.append((joint.idx_q, joint.idx_v, placement.rotation.copy()))
        self.n = len(self.actuated_q) + 6 * len(self.free)

    def to_q(self, x) -> np.ndarray:
        x = np.asarray(x, float)
        q = self.q_ref.copy()
        k = len(self.actuated_q)
        q[self.actuated_q] = x[:k]
        for idx_q, _idx_v, rotation in self.free:
            position, w = x[k:k + 3], x[k + 3:k + 6]
            k += 6
            placement = pin.SE3(rotation @ pin.exp3(w), position)
            q[idx_q:idx_q + 7] = pin.SE3ToXYZQUAT(placement)
        return q

    def from_q(self, q) -> np.ndarray:
        x = np.empty(self.n)
        k = len(self.actuated_q)
        x[:k] = q[self.actuated_q]
        for idx_q, _idx_v, rotation in self.free:
            placement = pin.XYZQUATToSE3(q[idx_q:idx_q + 7])
            x[k:k + 3] = placement.translation
            x[k + 3:k + 6] = pin.log3(rotation.T @ placement.rotation)
            k += 6
        return x

    def tangent_map(self, x, q) -> np.ndarray:
        """d(tangent of q)/d(ambient x) (nv x n)."""
        nv = self.system.model.nv
        out = np.zeros((nv, self.n))
        k = len(self.actuated_q)
        out[self.actuated_v, np.arange(k)] = 1.0
        for idx_q, idx_v, _rotation in self.free:
            placement = pin.XYZQUATToSE3(q[idx_q:idx_q + 7])
            out[idx_v:idx_v + 3, k:k + 3] = placement.rotation.T      # local linear velocity
            out[idx_v + 3:idx_v + 6, k + 3:k + 6] = pin.Jexp3(x[k + 3:k + 6])
            k += 6
        return out


class ManifoldSampler:
    def __init__(self, system, projector):
        self.system, self.projector = system, projector

    def plan(self, planner, builder, ends, goal, deadline) -> list:
        """The transition's waypoints with its main segment planned by OMPL: up to ATTEMPTS
        searches while the budget lasts, the first whose path passes the exact checks wins
        (OMPL checks edges at a resolution; the rebuilt path is proven clear or refused)."""
        _quiet_and_seeded()
        failures = []
        for attempt in range(ATTEMPTS):
            remaining = deadline - now()
            if remaining <= 0.05:
                break
            try:
                profile.set_stage(f"sampling {attempt + 1}: search")
                path = self._search(builder, ends, remaining / (ATTEMPTS - attempt), deadline,
                                    attempt)
                profile.set_stage(f"sampling {attempt + 1}: rebuild")
                return self._rebuild(planner, builder, ends, goal, path)
            except SegmentFailed as exc:
                failures.append(str(exc))
                if "time budget" in str(exc):
                    break
        if not failures:
            raise SegmentFailed("sampling: no time left in the motion's budget")
        raise SegmentFailed(f"sampling ({len(failures)} searches): "
                            + "; ".join(dict.fromkeys(failures)))

    def _search(self, builder, ends, budget, deadline, attempt=0) -> list:
        """One RRT-Connect search and its shortcut: the path's configurations."""
        from ompl import base as ob
        from ompl import geometric as og

        q_from, q_to, main = ends["from"], ends["to"], ends["main"]
        carried = Carried(self.system, main.held, main.locations, q_from, q_to)
        if carried.chain is not None:
            coordinates = carried
            low = self.system.model.lowerPositionLimit[carried.idx_q]
            high = self.system.model.upperPositionLimit[carried.idx_q]
        else:
            coordinates = _Coordinates(self.system, q_from)
            low, high = self._bounds(coordinates, q_from, q_to)
        space = ob.RealVectorStateSpace(coordinates.n)
        bounds = ob.RealVectorBounds(coordinates.n)
        for i in range(coordinates.n):
            bounds.setLow(i, float(low[i]))
            bounds.setHigh(i, float(high[i]))
        space.setBounds(bounds)
        if carried.chain is not None:
            self.kind = "joint space, free bodies carried"
            manifold, information = space, ob.SpaceInformation(space)
        else:
            self.kind = "projected on the held contacts"
            constraint = _HeldConstraint(self.system, main, coordinates, ob.Constraint)
            manifold = ob.ProjectedStateSpace(space, constraint)
            manifold.setDelta(DELTA)
            information = ob.ConstrainedSpaceInformation(manifold)
        # OMPL checks the states along each edge at this fraction of the space's extent
        information.setStateValidityCheckingResolution(CHECK_RESOLUTION)
        setup = og.SimpleSetup(information)
        checker = _Validity(builder, main, coordinates, [q_from, q_to])
        setup.setStateValidityChecker(checker)
        start_state, goal_state = manifold.allocState(), manifold.allocState()
        for name, state, q in (("start", start_state, q_from), ("end", goal_state, q_to)):
            # within the bounds: a posture's joint at its limit may lie beyond it by Ipopt's
            # bound relaxation (1e-8), and RRT-Connect waits for a goal inside them forever
            values = np.clip(coordinates.from_q(q), low, high).tolist()
            if carried.chain is not None:
                state[0:coordinates.n] = values
            else:
                state.copy(values)
            if not checker(state):
                raise SegmentFailed(f"sampling: the segment's {name} is not a state OMPL may "
                                    "use (closer to a body than the search's clearance)")
        setup.setStartAndGoalStates(start_state, goal_state)
        setup.setPlanner(og.RRTConnect(information))
        t0, search_end = time.perf_counter(), now() + budget * SEARCH_SHARE
        # the budget is CPU time (options.now), and a planner that sleeps (RRT-Connect waiting
        # for a valid goal) spends none: a wall-clock limit too, far beyond it
        wall_end = time.monotonic() + WALL_FACTOR * budget * SEARCH_SHARE + 1.0
        with profile.part("OMPL search"):
            solved = setup.solve(ob.PlannerTerminationCondition(
                lambda: now() > search_end or time.monotonic() > wall_end))
        self.last_solve_s = time.perf_counter() - t0
        if not solved or not setup.haveExactSolutionPath():
            raise SegmentFailed(f"OMPL's RRT-Connect ({self.kind}) found no path in "
                                f"{budget * SEARCH_SHARE:.2f} s ({checker.calls} states checked)")
        path = setup.getSolutionPath()
        # Shorten the path: OMPL's shortcutting in bounded rounds (its time-limited simplify
        # overran its limit by seconds here: each round checks many edges), while it helps
        simplifier = setup.getPathSimplifier()
        profile.set_stage(f"sampling {attempt + 1}: shortcut")
        stop = min(deadline - 0.3, now() + SHORTCUT_SHARE * budget)
        for _ in range(SHORTCUT_ROUNDS):
            if now() > stop or path.getStateCount() <= 2:
                break
            with profile.part("OMPL shortcut"):
                shorter = simplifier.reduceVertices(path, SHORTCUT_STEPS)
                shorter |= simplifier.partialShortcutPath(path, SHORTCUT_STEPS)
            if not shorter:
                break
        self.last_states = path.getStateCount()
        configurations = [coordinates.to_q([path.getState(i)[k] for k in range(coordinates.n)])
                          for i in range(path.getStateCount())]
        configurations[0], configurations[-1] = q_from, q_to
        main.carried = carried.chain is not None
        return configurations

    def _rebuild(self, planner, builder, ends, goal, configurations) -> list:
        """The search's path checked as a direct one, gap by gap (path.py), with the
        transition's retreat before it and its approach after it."""
        main = ends["main"]
        points = ends["before"]
        for a, b in zip(configurations, configurations[1:]):
            piece = builder.build(main, a, b, first=points[-1] if points else None)
            points = planner._join(points, piece)
        return planner._join(points, ends["after"])

    def _bounds(self, coordinates, q_from, q_to):
        model = self.system.model
        k = len(coordinates.actuated_q)
        low = np.empty(coordinates.n)
        high = np.empty(coordinates.n)
        low[:k] = model.lowerPositionLimit[coordinates.actuated_q]
        high[:k] = model.upperPositionLimit[coordinates.actuated_q]
        for idx_q, _idx_v, _rotation in coordinates.free:
            a, b = q_from[idx_q:idx_q + 3], q_to[idx_q:idx_q + 3]
            low[k:k + 3] = np.minimum(a, b) - POSITION_ROOM
            high[k:k + 3] = np.maximum(a, b) + POSITION_ROOM
            low[k + 3:k + 6], high[k + 3:k + 6] = -np.pi, np.pi
            k += 6
        return low, high


def _HeldConstraint(system, rules: Rules, coordinates, base_class):
    """An ob.Constraint (a subclass made here, so that OMPL is imported only when used)."""

    class HeldConstraint(base_class):
        def __init__(self):
            held = rules.constraints(system, 0.0)
            super().__init__(coordinates.n, max(held.size, 1), PROJECTION_TOLERANCE)
            self.held = held

        def function(self, x, out):
            with profile.part("OMPL constraint"):
                self._function(x, out)

        def jacobian(self, x, out):
            with profile.part("OMPL constraint"):
                self._jacobian(x, out)

        def _function(self, x, out):
            if not self.held.size:
                out[:] = 0.0
                return
            q = coordinates.to_q(x)
            pin.framesForwardKinematics(system.model, system.data, q)
            out[:] = self.held.values(system.data.oMf)

        def _jacobian(self, x, out):
            q = coordinates.to_q(x)
            _, jac = self.held.residual(Frames(system, q))
            out[:, :] = jac @ coordinates.tangent_map(x, q) if len(jac) else 0.0

    return HeldConstraint()


class _Validity:
    """OMPL's state validity: joint limits (the bounds) and the margin. Stability is left to
    the rebuilt path's force LP at every waypoint (it never bound on the scenarios, and the
    LP would double the cost of a state)."""

    def __init__(self, builder, rules, coordinates, ends):
        self.builder, self.rules, self.coordinates = builder, rules, coordinates
        # per pair, how close a state may bring it: CLEARANCE beyond the margin, or as close
        # as it is at either end if closer (an end may sit at the margin), so that the edges
        # OMPL checks at its resolution also pass the swept check of the rebuilt path
        # (the ends as OMPL's states give them back, less a slack: a state rebuilt from its
        # coordinates differs from the posture by the posture solver's tolerance)
        margin = builder.margin
        floors = [np.minimum(builder.sweep.lower_bounds(
            Frames(builder.system, coordinates.to_q(coordinates.from_q(q))), rules.pairs,
            margin + CLEARANCE), margin + CLEARANCE) for q in ends]
        self.floors = (np.maximum(np.minimum(*floors), margin) - WAYPOINT_SLACK
                       if rules.pairs else np.zeros(0))
        self.calls = 0
        self._last = None   # (q, lower bounds) of the state checked last

    def __call__(self, state) -> bool:
        with profile.part("OMPL validity"):
            return self._valid(state)

    def _valid(self, state) -> bool:
        self.calls += 1
        if now() > self.builder.deadline:
            return False
        x = [state[k] for k in range(self.coordinates.n)]
        q = self.coordinates.to_q(x)
        frames = Frames(self.builder.system, q)
        reach, sweep = self.builder.margin + CLEARANCE, self.builder.sweep
        if self._last is None:
            lower = sweep.lower_bounds(frames, self.rules.pairs, reach)
        else:   # OMPL checks the states along an edge in turn: most pairs stay far between them
            lower, _ = sweep.inherited_bounds(frames, self.rules.pairs, reach, self._last[1],
                                              self._last[0], q)
        self._last = (q, lower)
        return not np.any(lower < self.floors)
