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

from .carry import Carried
from .frames import Frames
from .held import HeldContacts
from .options import now

REPAIR_CLEARANCE = 0.002   # m beyond the margin that a repaired waypoint keeps (Rules.repair)
MAX_SUBDIVISIONS = 12      # halvings of one gap in the swept collision check
WAYPOINT_SLACK = 1e-5      # m: a waypoint's distance may fall short of the margin by this
                           # (the posture solver's own feasibility tolerance)


class SegmentFailed(Exception):
    """The segment cannot be done as asked; the message says why (first failing check)."""


@dataclass
class Rules:
    phase: str                         # "retreat" | "transfer" | "transit" | "approach" | "move"
    held: list                         # core Contact objects held all along
    locations: dict                    # id -> location of every contact involved
    lifted: object = None              # Contact lifted along the segment (approach/retreat)
    lift: tuple = (0.0, 0.0)           # its height at s = 0 and at s = 1
    movable: np.ndarray | None = None  # tangent dofs allowed to move (None: all)
    pairs: list = field(default_factory=list)
    load: tuple = ()                   # contact ids carrying the load at 0 < s <= 1
    load_at_start: tuple | None = None  # ... at s = 0 (None: as load)
    load_at_end: tuple | None = None    # ... at s = 1 (None: as load)
    stiffness: np.ndarray | None = None  # per tangent dof, the projection's weight (projection.py)
    carried: bool = False              # interpolate the robots' joints, free bodies carried (carry.py)
    spacing: float | None = None       # waypoint spacing (m) if not the options' (lift segments)
    repair: bool = False               # push pairs closer than the margin plus REPAIR_CLEARANCE away

    def constraints(self, system, s: float) -> HeldContacts:
        contacts = list(self.held)
        lift = {}
        if self.lifted is not None:
            contacts.append(self.lifted)
            lift[self.lifted.id] = (1.0 - s) * self.lift[0] + s * self.lift[1]
        return HeldContacts(system, contacts, self.locations, lift)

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


class SegmentBuilder:
    def __init__(self, system, projector, stability, sweep, margin, options, deadline):
        self.system, self.projector, self.stability = system, projector, stability
        self.sweep, self.margin, self.options, self.deadline = sweep, margin, options, deadline
        self._guess = None   # the forces of the waypoint checked last (stability's warm start)
        self._carry = None   # the segment's Carried coordinates when its rules say `carried`

    # --- waypoints ------------------------------------------------------------------------------
    def waypoint(self, rules: Rules, q_from, q_to, s: float) -> Waypoint:
        if self._carry is not None:
            guess = self._carry.interpolate(q_from, q_to, s)
        else:
            guess = pin.interpolate(self.system.model, q_from, q_to, s)
        held = rules.constraints(self.system, s)
        q, frames = self.projector.project(guess, held, rules.movable, rules.stiffness)
        if q is None:
            raise SegmentFailed(f"{rules.phase}: the held contacts cannot be kept at "
                                f"{100 * s:.0f} % of the way (no projection converged: a joint "
                                "limit or the arms' reach)")
        if rules.repair:
            q, frames = self._repaired(rules, held, q, frames)
            if q is None:
                raise SegmentFailed(f"{rules.phase}: at {100 * s:.0f} % of the way the pairs "
                                    "that come too close cannot be pushed away")
        point = Waypoint(q, frames, rules.phase, s)
        point.drift = held.drift(frames)
        return point

    def _repaired(self, rules, held, q, frames):
        """The waypoint moved off the pairs closer than the margin plus REPAIR_CLEARANCE (a
        Gauss-Newton step that keeps the held contacts): a straight path that grazes the floor
        or a link near one of its ends bends around it."""
        lower = self.sweep.lower_bounds(frames, rules.pairs, self.margin + REPAIR_CLEARANCE)
        if not len(lower) or float(np.min(lower)) >= self.margin + REPAIR_CLEARANCE - 1e-4:
            return q, frames
        return self.projector.clear(q, held, rules.pairs, self.margin, rules.movable,
                                    rules.stiffness, clearance=REPAIR_CLEARANCE)

    def exact(self, rules: Rules, q, s: float) -> Waypoint:
        """A segment's end as it is (not projected again): the two postures are the motion's
        first and last points exactly, held contacts within the posture solver's tolerance."""
        frames = Frames(self.system, q)
        point = Waypoint(q, frames, rules.phase, s)
        point.drift = rules.constraints(self.system, s).drift(frames)
        return point

    def densify(self, rules: Rules, q_from, q_to, points: list) -> list:
        """Waypoints until no collision item moves more than `spacing` between two (measured:
        its centre's displacement plus its turn times its bounding radius), checked in order
        as they come (the waypoint, then the gap before it), so that a path that fails does so
        at its first bad waypoint rather than after all of them are made."""
        spacing = rules.spacing or self.options.spacing
        self.check_waypoint(rules, points[0])
        out = [points[0]]
        stack = list(reversed(points[1:]))
        while stack:
            nxt = stack[-1]
            prev = out[-1]
            moved = self.sweep.measured_motion(prev.frames, nxt.frames)
            if moved > spacing and nxt.s - prev.s > 1e-4:
                self._check_time()
                stack.append(self.waypoint(rules, q_from, q_to, 0.5 * (prev.s + nxt.s)))
                continue
            stack.pop()
            self.check_waypoint(rules, nxt)
            self.sweep_gap(rules, prev, nxt)
            out.append(nxt)
        return out

    def build(self, rules: Rules, q_from, q_to, first: Waypoint | None = None) -> list:
        """The checked waypoints of a segment, its first (and last) end included."""
        self._carry = None
        if rules.carried:
            carry = Carried(self.system, rules.held, rules.locations, q_from, q_to)
            if carry.chain is None:
                raise SegmentFailed(f"{rules.phase}: the held contacts close a chain: the free "
                                    "bodies cannot simply be carried")
            self._carry = carry
        if first is not None:   # the previous segment's last waypoint, as this one's s = 0
            start = Waypoint(first.q, first.frames, rules.phase, 0.0, drift=first.drift)
        else:
            start = self.exact(rules, q_from, 0.0)
        end = self.exact(rules, q_to, 1.0)
        return self.densify(rules, q_from, q_to, [start, end])

    # --- checks ---------------------------------------------------------------------------------
    def check_waypoint(self, rules: Rules, point: Waypoint):
        self._check_time()
        if point.drift > self.options.max_contact_drift:
            raise SegmentFailed(f"{rules.phase}: a held contact drifts {point.drift * 1e3:.2f} mm")
        point.load = tuple(rules.load_at(point.s))
        margin, forces, torques = self.stability.check(point.frames, point.load, self._guess)
        if margin is None or margin < 0.0:
            what = "no contact forces balance it" if margin is None else \
                f"the contact forces needed leave the friction cones by {-margin:.3g} N"
            raise SegmentFailed(f"{rules.phase}: not statically stable at {100 * point.s:.0f} % "
                                f"of the way on {{{', '.join(point.load) or 'no contact'}}}: {what}")
        point.margin, point.forces, point.torques = margin, forces, torques
        self._guess = forces
        reach = self.margin + 2.5 * self.options.spacing
        point.lower = self.sweep.lower_bounds(point.frames, rules.pairs, reach)
        if len(point.lower):
            row = int(np.argmin(point.lower))
            pair, distance = rules.pairs[row], float(point.lower[row])
            point.distance, point.pair = distance, pair
            if distance < self.margin - WAYPOINT_SLACK:
                raise SegmentFailed(f"{rules.phase}: collision at {100 * point.s:.0f} % of the "
                                    f"way: {self._pair_name(pair)} {distance * 1e3:.1f} mm apart "
                                    f"(margin {self.margin * 1e3:.1f} mm)")

    def sweep_gap(self, rules, prev: Waypoint, nxt: Waypoint):
        """Prove the gap between two waypoints clear (sweep.py); a gap the certificate does
        not clear is cut at the middle of the executed path (the chord between the two
        waypoints, not a new waypoint) and each half is checked for the pairs left."""
        rows = np.arange(len(rules.pairs))
        self._check_chord(rules, prev.q, nxt.q, prev.lower, nxt.lower, rows, 0, prev, nxt)

    def _check_chord(self, rules, q_a, q_b, lower_a, lower_b, rows, depth, prev, nxt):
        pairs = self.sweep.index(rules.pairs)[rows]
        bounds = self.sweep.motion_bounds(q_a, q_b)
        failing = self.sweep.uncleared(pairs, lower_a, lower_b, bounds, self.margin)
        if not len(failing):
            return
        rows, lower_a, lower_b = rows[failing], lower_a[failing], lower_b[failing]
        if depth >= MAX_SUBDIVISIONS:
            raise SegmentFailed(f"{rules.phase}: the swept motion between "
                                f"{100 * prev.s:.1f} % and {100 * nxt.s:.1f} % of the way cannot "
                                f"be proven clear of {self._pair_name(rules.pairs[rows[0]])}")
        self._check_time()
        q_mid = self.sweep.chord(q_a, q_b, 0.5)
        frames = Frames(self.system, q_mid)
        lower_mid = self.sweep.lower_bounds(frames, self.sweep.index(rules.pairs)[rows], np.inf)
        worst = int(np.argmin(lower_mid))
        if lower_mid[worst] < self.margin - WAYPOINT_SLACK:
            raise SegmentFailed(f"{rules.phase}: collision between {100 * prev.s:.1f} % and "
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
