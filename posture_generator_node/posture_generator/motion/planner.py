"""MotionPlanner: the motion from one posture to an adjacent one (or to another posture of the
same contact set), direct first, on the constraint manifold with OMPL when that fails.

A transition k -> k+1 keeps the contacts common to both postures (each at its location) and
makes or breaks at most one:
  * transit (-C): C's pad first leaves along the normal (retreat, `approach_distance`), only the
    dofs that move C's surfaces but none of a held contact's moving; then everything moves to
    posture k+1 on the held contacts;
  * transfer (+C): everything moves on the held contacts to posture k+1 with C's pad backed off
    along the normal, then the pad comes in along the normal (approach).
The load is carried by the held contacts throughout (and by C at the waypoint where it still
or already touches). See path.py for how a segment is built and checked.
"""
import logging
import time
import traceback

import numpy as np

from ..core import errors
from ..core.errors import RequestError
from .options import MotionOptions, now
from . import profile
from .carry import Carried
from .path import REPAIR_CLEARANCE, WAYPOINT_SLACK, Rules, SegmentBuilder, SegmentFailed
from .projection import Projector
from .stability import StabilityCheck
from .sweep import SweptCollisions
from .trajectory import motion_json

_log = logging.getLogger(__name__)
FREE_BODY_STIFFNESS = 1e4
# m between the waypoints of an approach or a retreat: the joints' straight line between two
# of them keeps the pad within a tenth of a millimetre of the line along the normal (1 mm at
# 5 cm: the chord of the arm's arc)
LIFT_SPACING = 0.01
LOCATION_MATCH = 1e-6   # m, rad: a contact common to both postures must be at one location
# m along the normal: where the direct path's third variant takes the pad of the contact made
# (broken) on its way to (from) the approach's (retreat's) start, when the straight paths fail
VIA_DISTANCE = 0.15


class MotionError(RequestError):
    """The two postures cannot be joined by one motion whatever the path (a request error)."""


class MotionPlanner:
    """Plans motions in one System (built once, reused for many motions; not thread-safe)."""

    def __init__(self, system):
        self.system = system
        self.sweep = SweptCollisions(system)
        self.projector = Projector(system, self.sweep)
        self.stability = StabilityCheck(system)
        self._sampler = None
        # The direct path moves free bodies (objects, floating bases) along the straight line
        # between their two poses and lets the robots follow: the projection changes their dofs
        # only at a cost FREE_BODY_STIFFNESS times a joint's. An object then sweeps the convex
        # hull of its two poses, clear of a floor both of them clear, where a straight line in
        # joint space can swing it through.
        self.free_body_stiffness = np.ones(system.model.nv)
        self.free_body_stiffness[system.unactuated_dofs] = FREE_BODY_STIFFNESS

    def plan(self, start, goal, options: MotionOptions | None = None, margin=None) -> dict:
        """The motion JSON from `start` to `goal` (PostureStates); status found or not_found."""
        options = options or MotionOptions()
        started = time.perf_counter()
        timing = profile.Profile()
        with timing.active():
            motion = self._plan(start, goal, options, margin, started)
        motion["profile"] = timing.as_dict(motion["compute_time_s"])
        return motion

    def _plan(self, start, goal, options, margin, started) -> dict:
        deadline = now() + options.time_limit_s   # CPU time of this thread (options.now)
        margin = float(options.collision_margin if options.collision_margin is not None else
                       (self.system.margin if margin is None else margin))
        transition = self._transition(start, goal)
        builder = SegmentBuilder(self.system, self.projector, self.stability, self.sweep, margin,
                                 options, deadline)
        attempts = []
        waypoints, method = None, None
        ends = {}

        def direct():
            profile.set_stage("retreat and lifts")
            ends.update(self.segment_ends(builder, start, goal, transition, options))
            return self._direct(builder, ends, goal)

        methods = [("direct", direct)]
        if options.sampling:
            methods.append(("sampling", lambda: self._sampling(builder, ends, goal, deadline)))
        for name, run in methods:
            if now() >= deadline:
                attempts.append({"method": name, "message": "the motion's time budget ran out"})
                break
            try:
                waypoints, method = run(), name
                break
            except SegmentFailed as exc:
                attempts.append({"method": name, "message": str(exc)})
                if not ends:   # no retreat or lift to start from: no path of any kind
                    break
            except Exception as exc:   # a defect here must refuse the child, not fail the plan
                _log.error("motion planner failure (%s):\n%s", name, traceback.format_exc())
                attempts.append({"method": name,
                                 "message": f"internal error: {type(exc).__name__}: {exc}"})
        profile.set_stage("output")
        with profile.part("output"):
            motion = motion_json(self.system, start, goal, transition, waypoints, method, attempts,
                                 options, margin, 0.0)
        motion["compute_time_s"] = time.perf_counter() - started
        return motion

    # --- what the transition is -----------------------------------------------------------------
    def _transition(self, start, goal) -> dict:
        held = sorted(set(start.contacts) & set(goal.contacts))
        made = sorted(set(goal.contacts) - set(start.contacts))
        broken = sorted(set(start.contacts) - set(goal.contacts))
        if len(made) + len(broken) > 1:
            raise MotionError(errors.SCHEMA_VIOLATION, "to/contacts",
                              "a motion makes or breaks at most one contact: from "
                              f"{{{', '.join(start.contacts)}}} to {{{', '.join(goal.contacts)}}} "
                              f"makes {made or 'none'} and breaks {broken or 'none'}")
        for cid in held:
            if np.max(np.abs(start.locations[cid] - goal.locations[cid])) > LOCATION_MATCH:
                raise MotionError(errors.SCHEMA_VIOLATION, f"to/contacts/{cid}/location",
                                  f"contact {cid} is held by both postures but at different "
                                  "locations: a held contact cannot slide")
        locations = {**start.locations, **goal.locations}
        kind = "transfer" if made else "transit" if broken else "move"
        return {"kind": kind, "held": held, "made": made[0] if made else None,
                "broken": broken[0] if broken else None, "locations": locations}

    def _contacts(self, ids):
        return [self.system.contacts[c] for c in ids]

    def _pairs(self, ids):
        return self.system.collision_pairs(self._contacts(ids))

    def _side_dofs(self, contact, held_ids) -> np.ndarray | None:
        """Dofs that move the contact's surfaces but no held contact's (None if there are none:
        then every dof may move)."""
        mask = self.system.support_mask
        moving = mask[contact.a.joint_id] | mask[contact.b.joint_id]
        for held in self._contacts(held_ids):
            moving &= ~(mask[held.a.joint_id] | mask[held.b.joint_id])
        return moving if moving.any() else None

    # --- the direct path ------------------------------------------------------------------------
    def segment_ends(self, builder, start, goal, t, options) -> dict:
        """The parts of a transition around its main segment: the retreat's checked waypoints
        (`before`), the main segment's ends and rules, the approach's rules (or None)."""
        held, d = self._contacts(t["held"]), options.approach_distance
        loc = t["locations"]
        held_ids = tuple(t["held"])
        before, q_from = [], start.q
        if t["broken"] is not None and d > 0:
            contact = self.system.contacts[t["broken"]]
            retreat = Rules("retreat", held, loc, contact, (0.0, d),
                            self._side_dofs(contact, t["held"]),
                            self._pairs(held_ids + (contact.id,)), held_ids,
                            load_at_start=held_ids + (contact.id,),
                            spacing=min(options.spacing, LIFT_SPACING), repair=True)
            q_from = self._lifted(start.q, retreat, 1.0, builder.margin)
            before = builder.build(retreat, start.q, q_from)
        far = None   # the via pad pose's rules, the posture it is lifted from, its s
        if t["broken"] is not None and 0 < d < VIA_DISTANCE:
            far = (Rules("retreat", held, loc, contact, (0.0, VIA_DISTANCE),
                         self._side_dofs(contact, t["held"]), retreat.pairs, held_ids),
                   start.q, 1.0)
        q_to, approach = goal.q, None
        if t["made"] is not None and d > 0:
            contact = self.system.contacts[t["made"]]
            approach = Rules("approach", held, loc, contact, (d, 0.0),
                             self._side_dofs(contact, t["held"]),
                             self._pairs(held_ids + (contact.id,)), held_ids,
                             load_at_end=held_ids + (contact.id,),
                             spacing=min(options.spacing, LIFT_SPACING), repair=True)
            q_to = self._lifted(goal.q, approach, 0.0, builder.margin)
            # the approach's checked waypoints, made before any main segment: they do not
            # depend on the main segment's path (which ends at q_to exactly, whatever the
            # method), so an approach that cannot be done fails the transition at once
            # instead of after every direct and sampled main segment
            after = builder.build(approach, q_to, goal.q)
            if d < VIA_DISTANCE:
                far = (Rules("approach", held, loc, contact, (VIA_DISTANCE, 0.0),
                             self._side_dofs(contact, t["held"]), approach.pairs, held_ids),
                       goal.q, 0.0)
        main = Rules(t["kind"], held, loc, pairs=self._pairs(held_ids), load=held_ids,
                     load_at_start=None if before else tuple(start.contacts),
                     load_at_end=None if approach else tuple(goal.contacts), repair=True)
        return {"before": before, "from": q_from, "to": q_to, "main": main,
                "approach": approach, "after": after if approach is not None else [],
                "far": far}

    def _direct(self, builder, ends, goal):
        """The straight path, its waypoints pushed off the pairs that come closer than the
        margin (a path that grazes the floor or folds a wrist onto itself bends around it, the
        held contacts kept), in three variants, the first that passes wins: 1, the robots'
        joints on a straight line with the free bodies carried; 2, for a transition that makes
        or breaks a contact, two such lines through the posture with that contact's pad
        VIA_DISTANCE off along the normal (an arm that would sweep its pad or wrist through
        the object on its way to the approach's start comes in from farther out, see _via);
        3, the free bodies on the straight line between their poses with the robots following
        (the least change of their joints). Variant 2 before 3: it passes where 3 does on the
        scenarios at about its cost, and where 3 fails it often does so late and dearly (a
        projection that flips a wrist, subdivided down to the smallest step)."""
        failures = []
        main, before = ends["main"], ends["before"]

        def straight(carried, stiffness):
            main.carried, main.stiffness = carried, stiffness
            builder.screen(main, ends["from"], ends["to"])
            points = self._join(before, builder.build(main, ends["from"], ends["to"],
                                                      first=before[-1] if before else None))
            return self._join(points, ends["after"])

        variants = [("", lambda: straight(True, None))]
        if ends.get("far") is not None:
            variants.append((f"via the pad {100 * VIA_DISTANCE:.0f} cm off: ",
                             lambda: self._via(builder, ends)))
        variants.append(("", lambda: straight(False, self.free_body_stiffness)))
        try:
            for number, (label, run) in enumerate(variants):
                profile.set_stage(f"direct {number + 1}")
                try:
                    return run()
                except SegmentFailed as exc:
                    failures.append(label + str(exc))
                    if "time budget" in str(exc):
                        break
        finally:
            main.carried, main.stiffness = False, None
        raise SegmentFailed("; ".join(dict.fromkeys(failures)))

    def _via(self, builder, ends):
        """The main segment as two straight ones through the posture with the made (broken)
        contact's pad VIA_DISTANCE off along the normal, lifted from the goal (start) by the
        pad's side alone where it can: the pad reaches the approach's start (leaves the
        retreat's end) along the normal. The robots' joints on straight lines with the free
        bodies carried (or, where the held contacts close a chain, the free bodies stiff);
        each segment screened before it is built, so that a via path that also goes through
        something costs a few projections."""
        main, before = ends["main"], ends["before"]
        far, base, s = ends["far"]
        q_via = self._lifted(base, far, s, builder.margin)
        chained = Carried(self.system, main.held, main.locations, ends["from"], q_via).chain
        main.carried, main.stiffness = (True, None) if chained is not None else \
            (False, self.free_body_stiffness)
        builder.screen(main, ends["from"], q_via)
        builder.screen(main, q_via, ends["to"])
        points = self._join(before, builder.build(main, ends["from"], q_via,
                                                  first=before[-1] if before else None))
        points = self._join(points, builder.build(main, q_via, ends["to"], first=points[-1]))
        return self._join(points, ends["after"])

    def _lifted(self, q, rules, s, margin):
        """The configuration at fraction s of a lift segment, from q and clear of collisions:
        moving only the dofs of the pad's side when they can do it, else every dof (the held
        contacts then carry the other body away from the pad; a wrist at its joint limit cannot
        lift the pad straight), else every dof with the free bodies stiff."""
        held = rules.constraints(self.system, s)
        side = rules.movable
        tries = ([(side, None)] if side is not None else []) + [
            (None, None), (None, self.free_body_stiffness)]
        reason = "joint limits or reach"
        for movable, stiffness in tries:
            # the pairs that come too close pushed away by the redundancy (projection.py)
            with profile.part("repair"):
                lifted, frames = self.projector.project(q, held, movable, stiffness, rules.pairs,
                                                        margin + REPAIR_CLEARANCE)
            if lifted is None:
                continue
            with profile.part("collision at waypoints"):
                lower = self.sweep.lower_bounds(frames, rules.pairs, margin)
            if len(lower) and float(np.min(lower)) < margin - WAYPOINT_SLACK:
                row = int(np.argmin(lower))
                reason = (f"{self._pair_name(rules.pairs[row])} would be "
                          f"{lower[row] * 1e3:.1f} mm apart")
                continue
            rules.movable, rules.stiffness = movable, stiffness
            return lifted
        raise SegmentFailed(f"{rules.phase}: the pad cannot be moved "
                            f"{max(rules.lift) * 100:.0f} cm along the normal of contact "
                            f"{rules.lifted.id} ({reason})")

    def _pair_name(self, pair) -> str:
        g = self.system.geometries
        return f"{g[pair[0]].entity}/{g[pair[0]].link} and {g[pair[1]].entity}/{g[pair[1]].link}"

    @staticmethod
    def _join(first: list, second: list) -> list:
        """Two segments' waypoints; where they meet, the waypoint of the one that carries less
        (the end of a retreat is the start of the transit, described by the transit's rules)."""
        if not first or not second:
            return first or second
        return first[:-1] + second

    # --- sampling on the constraint manifold ----------------------------------------------------
    def _sampling(self, builder, ends, goal, deadline):
        from .sampling import ManifoldSampler
        if self._sampler is None:
            self._sampler = ManifoldSampler(self.system, self.projector)
        return self._sampler.plan(self, builder, ends, goal, deadline)
