"""The options of a motion (the `motion_options` of a planning request, `options` of a motion
request); docs/contracts.md lists them with their defaults."""
import time
from dataclasses import dataclass, fields

from ..core import errors
from ..core.errors import RequestError


@dataclass(frozen=True)
class MotionOptions:
    approach_distance: float = 0.05   # m along the normal: approach of a made, retreat of a broken contact
    velocity_scale: float = 0.25      # fraction of the URDF velocity limits the timing uses
    spacing: float = 0.1              # m: most a collision item may move between two waypoints (bound)
    time_limit_s: float = 5.0         # budget of one motion, CPU s of its thread (direct and sampling)
    sampling: bool = True             # when the direct path fails, plan on the constraint manifold (OMPL)
    collision_margin: float | None = None   # default: the posture's (scenario's) margin
    max_contact_drift: float = 1e-3   # m: a held contact's corners off their place, at most

    @classmethod
    def from_dict(cls, values: dict | None, where: str = "motion_options") -> "MotionOptions":
        values = dict(values or {})
        known = {f.name: f for f in fields(cls)}
        for key in values:
            if key not in known:
                raise RequestError(errors.SCHEMA_VIOLATION, f"{where}/{key}",
                                   f"unknown motion option (known: {', '.join(known)})")
        options = cls(**values)
        for name in ("approach_distance", "spacing", "time_limit_s", "velocity_scale",
                     "max_contact_drift"):
            value = getattr(options, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0:
                raise RequestError(errors.SCHEMA_VIOLATION, f"{where}/{name}",
                                   "must be a number >= 0")
        if options.spacing <= 0 or options.velocity_scale <= 0 or options.time_limit_s <= 0:
            raise RequestError(errors.SCHEMA_VIOLATION, where,
                               "spacing, velocity_scale and time_limit_s must be > 0")
        return options

    def as_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}


def now() -> float:
    """The clock of a motion's time budget: the planning thread's CPU time, so that a loaded
    or paused machine slows a motion down without turning it into a refusal (as for postures,
    whose time limit counts the same clock)."""
    return time.thread_time()
