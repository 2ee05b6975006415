"""Building and checking one segment of a motion (a retreat, a transfer or transit, an approach).

A segment goes from one configuration to another under fixed rules: the contacts held (each at
its location, one of them possibly lifted along its normal by an amount that varies linearly
along the segment), the dofs allowed to move, the collision pairs that must keep the margin,
and the contacts that carry the load. Waypoints are the straight interpolation between the two
ends projected onto the held contacts (Gauss-Newton); they are added until no collision item
moves more than `spacing` between two of them, then each is checked (joint limits, the force
LP) and each gap between two is proven collision-free (sweep.py), gaps that cannot be proven
being cut in two.
"""
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from . import profile
from .carry import Carried
from .frames import Frames
from .held import HeldContacts
from .options import now

REPAIR_CLEARANCE = 0.002   # m beyond the margin that a repaired waypoint keeps (Rules.repair)
MAX_SUBDIVISIONS = 12      # halvings of one gap in the swept collision check
MIN_STEP = 1e-4            # of a segment: the closest two waypoints may be made
GAP_DRIFT_SHARE = 0.5      # of max_contact_drift: the most a held contact drifts midway
                           # between two waypoints (more: a waypoint is put in between)
WAYPOINT_REACH = 0.02      # m beyond the margin: pairs whose distance a waypoint computes
SCREEN_SAMPLES = 8         # fractions of the way that screening looks at (SegmentBuilder.screen)
WAYPOINT_SLACK = 1e-5      # m: a waypoint's distance may fall short of the margin by this
                           # (the posture solver's own feasibility tolerance)


class SegmentFailed(Exception):
    """The segment cannot be done as asked; the message says why (first failing check)."""


class GapNotClear(Exception):
    """The swept motion between two waypoints is not proven clear (the message says why)."""


@dataclass
class Rules:
    phase: str                         # "retreat" | "transfer" | "transit" | "approach" | "move"
    held: list                         # core Contact objects held all along
    locations: dict                    # id -> location of every contact involved
    lifted: object = None              # Contact lifted along the segment (approach/retreat)
    lift: tuple = (0.0, 0.0)           # its height at s = 0 and at s = 1
    movable: np.ndarray | None = None  # tangent dofs a waypoint moves (None: all; all too
                                       # where these cannot hold the contacts: waypoint)
    pairs: list = field(default_factory=list)
    load: tuple = ()                   # contact ids carrying the load at 0 < s <= 1
    load_at_start: tuple | None = None  # ... at s = 0 (None: as load)
    load_at_end: tuple | None = None    # ... at s = 1 (None: as load)
    stiffness: np.ndarray | None = None  # per tangent dof, the projection's weight (projection.py)
    carried: bool = False              # interpolate the robots' joints, free bodies carried (carry.py)
    spacing: float | None = None       # waypoint spacing (m) of the lifted pad's items, if not
                                       # the options' (lift segments; other items: the options')
    repair: bool = False               # push pairs closer than the margin plus REPAIR_CLEARANCE away
    _held: HeldContacts | None = field(default=None, init=False, repr=False, compare=False)

    def constraints(self, system, s: float) -> HeldContacts:
        """The contacts held at fraction s of the segment (one object per segment, its lift
        set for s: use it before asking for another s)."""
        if self._held is None:
            contacts = list(self.held) + ([self.lifted] if self.lifted is not None else [])
            self._held = HeldContacts(system, contacts, self.locations)
        if self.lifted is not None:
            self._held.set_lift(self.lifted.id, (1.0 - s) * self.lift[0] + s * self.lift[1])
        return self._held

    def load_at(self, s: float) -> tuple:
        if s <= 0.0 and self.load_at_start is not None:
            return self.load_at_start
        if s >= 1.0 and self.load_at_end is not None:
            return self.load_at_end
        return self.load


@dataclass
class Waypoint:
    q: np.ndarray
    frames: object
    phase: str
    s: float
    load: tuple = ()
    forces: dict = field(default_factory=dict)
    torques: np.ndarray | None = None
    margin: float | None = None
    distance: float = float("inf")
    pair: tuple | None = None
    drift: float = 0.0
    lower: np.ndarray | None = None    # per collision pair: a lower bound of its distance
    exact: np.ndarray | None = None    # per collision pair: lower is coal's distance
    checked: bool = False              # check_waypoint passed
    gap_drift: float = 0.0             # the held contacts' drift midway from the waypoint before


class SegmentBuilder:
    def __init__(self, system, projector, stability, sweep, margin, options, deadline):
        self.system, self.projector, self.stability = system, projector, stability
        self.sweep, self.margin, self.options, self.deadline = sweep, margin, options, deadline
        self._guess = None   # the forces of the waypoint checked last (stability's warm start)
        self._carry = None   # the segment's Carried coordinates when its rules say `carried`

    # --- waypoints ------------------------------------------------------------------------------
    def waypoint(self, rules: Rules, before: Waypoint, after: Waypoint) -> Waypoint:
        """The waypoint halfway between two (its guess: their midpoint, in the segment's
        coordinates), projected onto the held contacts and, with `rules.repair`, pushed off the
        pairs closer than the margin plus REPAIR_CLEARANCE."""
        s = 0.5 * (before.s + after.s)
        guess = self._interpolate(before.q, after.q, 0.5)
        held = rules.constraints(self.system, s)
        with profile.part("projection"):
            q, frames = self.projector.project(guess, held, rules.movable, rules.stiffness)
            if q is None and rules.movable is not None:
                # the pad's side alone cannot hold the contacts here (S1's approach: a wrist
                # joint at its limit leaves the arm one dof short halfway): every dof, as
                # MotionPlanner._lifted falls back to for the lift's end
                q, frames = self.projector.project(guess, held, None, rules.stiffness)
        if q is None:
            raise SegmentFailed(f"{rules.phase}: the held contacts cannot be kept at "
                                f"{100 * s:.0f} % of the way (no projection converged: a joint "
                                "limit or the arms' reach)")
        point = Waypoint(q, frames, rules.phase, s)
        point.lower, point.exact = self._lower_bounds(rules, frames, before)
        if rules.repair and len(point.lower) and \
                float(np.min(point.lower)) < self.margin + REPAIR_CLEARANCE - 1e-4 and \
                not len(self.sweep.passes_through(point.lower, rules.pairs)):
            with profile.part("repair"):
                self._repair(rules, held, point)
        point.drift = held.drift(point.frames)
        return point

    def _interpolate(self, q_a, q_b, s: float) -> np.ndarray:
        """The segment's straight line: in the carried coordinates when it has them."""
        if self._carry is not None:
            return self._carry.interpolate(q_a, q_b, s)
        return pin.interpolate(self.system.model, q_a, q_b, s)

    def _repair(self, rules, held, point):
        """The waypoint moved off the pairs closer than the margin plus REPAIR_CLEARANCE, the
        held contacts kept (projection.py): a straight path that grazes the floor or a link
        bends around it (check_waypoint then says whether it keeps the margin). A waypoint
        where a pair passes through (sweep.passes_through) is left alone: the straight path
        goes through something there, and which side to go round is a question for the
        sampling planner."""
        q, frames = self.projector.project(point.q, held, rules.movable, rules.stiffness,
                                           rules.pairs, self.margin + REPAIR_CLEARANCE)
        if q is not None:
            point.lower, point.exact = self._lower_bounds(rules, frames, point, q)
            point.q, point.frames = q, frames

    def _lower_bounds(self, rules, frames, near: Waypoint | None = None, q=None):
        """Per pair of the rules, a lower bound of its distance, and whether it is coal's:
        coal's for the pairs whose bounding volumes are within WAYPOINT_REACH of the margin
        (the others' bounds are replaced by coal's distances when a gap's certificate needs
        them, _check_chord). From a nearby waypoint's bounds when given (the pairs far
        enough there need no new look, sweep.inherited_bounds)."""
        reach = self.margin + WAYPOINT_REACH
        with profile.part("collision at waypoints"):
            if near is not None and near.lower is not None:
                return self.sweep.inherited_bounds(frames, rules.pairs, reach, near.lower,
                                                   near.q, frames.q if q is None else q)
            return self.sweep.lower_bounds(frames, rules.pairs, reach, with_exact=True)

    def exact(self, rules: Rules, q, s: float) -> Waypoint:
        """A segment's end as it is (not projected again): the two postures are the motion's
        first and last points exactly, held contacts within the posture solver's tolerance."""
        frames = Frames(self.system, q)
        point = Waypoint(q, frames, rules.phase, s)
        point.drift = rules.constraints(self.system, s).drift(frames)
        return point

    def densify(self, rules: Rules, points: list) -> list:
        """Waypoints until no collision item moves more than its spacing between two (measured:
        its centre's displacement plus its turn times its bounding radius), checked in order
        as they come (the waypoint, then the gap before it), so that a path that fails does so
        at its first bad waypoint rather than after all of them are made. With `rules.repair`,
        a gap that cannot be proven clear gets a waypoint in its middle (pushed off the pairs
        too close) rather than failing the segment."""
        scale = self._spacing_scale(rules)
        self.check_waypoint(rules, points[0])
        out = [points[0]]
        stack = list(reversed(points[1:]))
        while stack:
            nxt = stack[-1]
            prev = out[-1]
            splittable = nxt.s - prev.s > MIN_STEP
            with profile.part("spacing"):
                moved = self.sweep.measured_motion(prev.frames, nxt.frames, scale)
            if moved > 1.0 and splittable:
                self._check_time()
                stack.append(self.waypoint(rules, prev, nxt))
                continue
            self.check_waypoint(rules, nxt)
            if not self._gap_holds(rules, prev, nxt):
                if not splittable:
                    raise SegmentFailed(f"{rules.phase}: a held contact drifts "
                                        f"{nxt.gap_drift * 1e3:.2f} mm between "
                                        f"{100 * prev.s:.1f} % and {100 * nxt.s:.1f} % of the way")
                self._check_time()
                stack.append(self.waypoint(rules, prev, nxt))
                continue
            try:
                self.sweep_gap(rules, prev, nxt)
            except GapNotClear as exc:
                if not (rules.repair and splittable):
                    raise SegmentFailed(str(exc)) from None
                self._check_time()
                stack.append(self.waypoint(rules, prev, nxt))
                continue
            stack.pop()
            out.append(nxt)
        return out

    def _spacing_scale(self, rules: Rules) -> np.ndarray:
        """Per collision item, 1 / the most it may move between two waypoints: the options'
        spacing, and a lift segment's own (finer) spacing for the items on the two bodies of
        the lifted contact (the pad's chord along the normal is what it bounds; the arm's
        other links, which the lift's projection may swing by some centimetres, are spaced
        as in any segment: the gaps' certificate and the drift check midway hold for them
        whatever the spacing)."""
        scale = np.full(len(self.system.geometries), 1.0 / self.options.spacing)
        if rules.spacing and rules.spacing < self.options.spacing:
            if rules.lifted is None:
                scale[:] = 1.0 / rules.spacing
            else:
                joints = self.sweep.item_joints
                on_pad = (joints == rules.lifted.a.joint_id) | (joints == rules.lifted.b.joint_id)
                scale[on_pad] = 1.0 / rules.spacing
        return scale

    def build(self, rules: Rules, q_from, q_to, first: Waypoint | None = None) -> list:
        """The checked waypoints of a segment, its first (and last) end included."""
        self._use_coordinates(rules, q_from, q_to)
        if first is not None:   # the previous segment's last waypoint, as this one's s = 0
            start = Waypoint(first.q, first.frames, rules.phase, 0.0, drift=first.drift)
        else:
            start = self.exact(rules, q_from, 0.0)
        end = self.exact(rules, q_to, 1.0)
        return self.densify(rules, [start, end])

    def _use_coordinates(self, rules, q_from, q_to):
        self._carry = None
        if rules.carried:
            carry = Carried(self.system, rules.held, rules.locations, q_from, q_to)
            if carry.chain is None:
                raise SegmentFailed(f"{rules.phase}: the held contacts close a chain: the free "
                                    "bodies cannot simply be carried")
            self._carry = carry

    def screen(self, rules: Rules, q_from, q_to):
        """A quick look along a segment before it is built: its straight line at a few
        fractions of the way, projected onto the held contacts; a pair that passes through
        at one of them (sweep.passes_through: no push repairs that) fails the segment at
        once instead of after its waypoints up to there are made and proven."""
        self._use_coordinates(rules, q_from, q_to)
        for k in range(1, SCREEN_SAMPLES):
            s = k / SCREEN_SAMPLES
            with profile.part("screening"):
                q, frames = self.projector.project(self._interpolate(q_from, q_to, s),
                                                   rules.constraints(self.system, s),
                                                   rules.movable, rules.stiffness)
                if q is None:   # the waypoints' own guesses may do better: left to them
                    continue
                lower = self.sweep.lower_bounds(frames, rules.pairs, self.margin)
            through = self.sweep.passes_through(lower, rules.pairs) if len(lower) else []
            if len(through):
                row = through[int(np.argmin(lower[through]))]
                raise SegmentFailed(f"{rules.phase}: the straight path goes through at "
                                    f"{100 * s:.0f} % of the way: "
                                    f"{self._pair_name(rules.pairs[row])} "
                                    f"{lower[row] * 1e3:.1f} mm apart")

    # --- checks ---------------------------------------------------------------------------------
    def check_waypoint(self, rules: Rules, point: Waypoint):
        if point.checked:
            return
        self._check_time()
        if point.drift > self.options.max_contact_drift:
            raise SegmentFailed(f"{rules.phase}: a held contact drifts {point.drift * 1e3:.2f} mm")
        point.load = tuple(rules.load_at(point.s))
        with profile.part("stability"):
            margin, forces, torques = self.stability.check(point.frames, point.load, self._guess)
        if margin is None or margin < 0.0:
            what = "no contact forces balance it" if margin is None else \
                f"the contact forces needed leave the friction cones by {-margin:.3g} N"
            raise SegmentFailed(f"{rules.phase}: not statically stable at {100 * point.s:.0f} % "
                                f"of the way on {{{', '.join(point.load) or 'no contact'}}}: {what}")
        point.margin, point.forces, point.torques = margin, forces, torques
        self._guess = forces
        if point.lower is None:
            point.lower, point.exact = self._lower_bounds(rules, point.frames)
        if len(point.lower):
            row = int(np.argmin(point.lower))
            pair, distance = rules.pairs[row], float(point.lower[row])
            point.distance, point.pair = distance, pair
            if distance < self.margin - WAYPOINT_SLACK:
                raise SegmentFailed(f"{rules.phase}: collision at {100 * point.s:.0f} % of the "
                                    f"way: {self._pair_name(pair)} {distance * 1e3:.1f} mm apart "
                                    f"(margin {self.margin * 1e3:.1f} mm)")
        point.checked = True

    def _gap_holds(self, rules, prev: Waypoint, nxt: Waypoint) -> bool:
        """Whether the held contacts keep within GAP_DRIFT_SHARE of their tolerance in the
        middle of the executed path between two waypoints (joints linear, free bodies along
        the chord), where the drift of a straight line off the curved manifold is largest;
        nxt.gap_drift says how far they were."""
        if not rules.held and rules.lifted is None:
            return True
        with profile.part("drift between waypoints"):
            middle = Frames(self.system, self.sweep.chord(prev.q, nxt.q, 0.5))
            nxt.gap_drift = rules.constraints(self.system, 0.5 * (prev.s + nxt.s)).drift(middle)
        return nxt.gap_drift <= GAP_DRIFT_SHARE * self.options.max_contact_drift

    def sweep_gap(self, rules, prev: Waypoint, nxt: Waypoint):
        """Prove the gap between two waypoints clear (sweep.py), or raise GapNotClear; a gap
        the certificate does not clear is cut at the middle of the executed path (the chord
        between the two waypoints, not a new waypoint) and each half is checked for the pairs
        left."""
        rows = np.arange(len(rules.pairs))
        with profile.part("collision between waypoints"):
            self._check_chord(rules, prev.q, nxt.q, prev.lower, nxt.lower, rows, 0, prev, nxt)

    def _check_chord(self, rules, q_a, q_b, lower_a, lower_b, rows, depth, prev, nxt):
        bounds = self.sweep.pair_bounds(q_a, q_b, rules.pairs, rows)
        failing = self.sweep.uncleared(lower_a, lower_b, bounds, self.margin)
        if depth == 0 and len(failing):   # the waypoints' sphere gaps made exact where needed
            for point in (prev, nxt):
                self.sweep.refine(point.frames, rules.pairs, point.lower, point.exact,
                                  rows[failing])
            failing = failing[self.sweep.uncleared(lower_a[failing], lower_b[failing],
                                                   bounds[failing], self.margin)]
        if not len(failing):
            return
        rows, lower_a, lower_b = rows[failing], lower_a[failing], lower_b[failing]
        if depth >= MAX_SUBDIVISIONS:
            raise GapNotClear(f"{rules.phase}: the swept motion between "
                              f"{100 * prev.s:.1f} % and {100 * nxt.s:.1f} % of the way cannot "
                              f"be proven clear of {self._pair_name(rules.pairs[rows[0]])}")
        self._check_time()
        q_mid = self.sweep.chord(q_a, q_b, 0.5)
        frames = Frames(self.system, q_mid)
        lower_mid = self.sweep.distances_of(frames, rules.pairs, rows)
        worst = int(np.argmin(lower_mid))
        if lower_mid[worst] < self.margin - WAYPOINT_SLACK:
            raise GapNotClear(f"{rules.phase}: collision between {100 * prev.s:.1f} % and "
                              f"{100 * nxt.s:.1f} % of the way: "
                              f"{self._pair_name(rules.pairs[rows[worst]])} "
                              f"{lower_mid[worst] * 1e3:.1f} mm apart "
                              f"(margin {self.margin * 1e3:.1f} mm)")
        self._check_chord(rules, q_a, q_mid, lower_a, lower_mid, rows, depth + 1, prev, nxt)
        self._check_chord(rules, q_mid, q_b, lower_mid, lower_b, rows, depth + 1, prev, nxt)

    # --- helpers --------------------------------------------------------------------------------
    def _check_time(self):
        if now() > self.deadline:
            raise SegmentFailed("the motion's time budget ran out")

    def _pair_name(self, pair) -> str:
        g = self.system.geometries
        a, b = g[pair[0]], g[pair[1]]
        return f"{a.entity}/{a.link} and {b.entity}/{b.link}"
