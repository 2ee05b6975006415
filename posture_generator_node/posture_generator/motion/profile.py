"""Where a motion's computation time goes: per stage (each direct attempt, the sampling search,
its shortcutting, the rebuild of its path, the output) and per part (projections, force LPs,
collision checks at waypoints and along gaps, OMPL's own work, ...), as the motion JSON's
`profile` reports it (docs/contracts.md, "Motions").

One Profile per motion, made current for the thread that plans it (`with profile.active():`);
the parts are timed where they happen (`with part("projection"):`) and count only their own
time (a part inside another is subtracted from it), so that the parts add up to the motion's
time. Timing costs about a microsecond per part; with no current profile, `part` does nothing
but look the profile up.
"""
import threading
import time
from collections import defaultdict
from contextlib import contextmanager

_local = threading.local()


class Profile:
    def __init__(self):
        self.stages = defaultdict(float)     # stage -> wall time in it (s)
        self.parts = defaultdict(float)      # part -> its own time (s), over all stages
        self.counts = defaultdict(int)       # part -> times entered
        self.stage = "setup"
        self._stage_started = None
        self._stack = []                     # [part, started, time of the parts inside it]

    @contextmanager
    def active(self):
        previous = getattr(_local, "profile", None)
        _local.profile = self
        self._stage_started = time.perf_counter()
        try:
            yield self
        finally:
            self._close_stage()
            _local.profile = previous

    def set_stage(self, name: str):
        """The stage that the time from now on belongs to."""
        self._close_stage()
        self.stage = name
        self._stage_started = time.perf_counter()

    def _close_stage(self):
        if self._stage_started is not None:
            self.stages[self.stage] += time.perf_counter() - self._stage_started
            self._stage_started = time.perf_counter()

    def enter(self, name: str):
        self._stack.append([name, time.perf_counter(), 0.0])

    def leave(self):
        name, started, inner = self._stack.pop()
        elapsed = time.perf_counter() - started
        self.parts[name] += elapsed - inner
        self.counts[name] += 1
        if self._stack:
            self._stack[-1][2] += elapsed

    def as_dict(self, total_s: float) -> dict:
        """Seconds per stage and per part (the rest of the motion's time: `other`), and how
        many times each part ran."""
        parts = dict(self.parts)
        parts["other"] = max(total_s - sum(parts.values()), 0.0)
        return {"stages": {k: round(v, 6) for k, v in self.stages.items()},
                "parts": {k: round(v, 6) for k, v in sorted(parts.items())},
                "counts": dict(sorted(self.counts.items()))}


@contextmanager
def part(name: str):
    profile = getattr(_local, "profile", None)
    if profile is None:
        yield
        return
    profile.enter(name)
    try:
        yield
    finally:
        profile.leave()


def set_stage(name: str):
    profile = getattr(_local, "profile", None)
    if profile is not None:
        profile.set_stage(name)


def count(name: str, n: int = 1):
    profile = getattr(_local, "profile", None)
    if profile is not None:
        profile.counts[name] += n
