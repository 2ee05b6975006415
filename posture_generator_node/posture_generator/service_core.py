"""What the SolvePosture service does, without ROS: JSON text in, (success, code, message, JSON) out.

The node (posture_generator_node.py) is a thin shell around :class:`PostureService`, so that
everything a request can get wrong is tested here and on the wire alike.

Contract of :meth:`PostureService.handle` (the fields of the SolvePosture response):

* ``success`` is True iff the request was valid and the solver ran to a status: the posture
  result is in ``result_json`` and its ``status`` says whether the posture is feasible
  (``solved``) or not (``unreachable``, ``infeasible``, ``not_found``, ``time_limit``,
  ``solver_error``), and its ``message`` why not.
  ``error_code`` is then empty.
* ``success`` is False when the request was refused or the node failed: ``error_code`` is one of
  the codes of ``posture_generator.core.errors`` (INVALID_JSON, SCHEMA_VIOLATION, NOT_FINITE,
  UNKNOWN_SCENARIO, UNKNOWN_ENTITY, UNKNOWN_SURFACE, UNKNOWN_CONTACT, UNKNOWN_JOINT,
  UNKNOWN_LINK, SURFACE_REUSED, INVALID_MODEL, PATH_NOT_ALLOWED, INVALID_SCENARIO,
  REQUEST_TOO_LARGE, INTERNAL_ERROR) or of ``posture_generator.core.limits``
  (PROBLEM_TOO_LARGE, CONTRADICTORY_POSTURE), ``message`` is ``"<field>: <what is wrong>"``
  (at most MAX_MESSAGE_CHARS characters) and ``result_json`` is empty.

Order of the checks (each refusal is cheap compared with a solve): size in bytes, strict JSON,
nesting depth, finite numbers, the request schema, magnitudes (every number within
limits.MAX_MAGNITUDE, quaternions of non-zero norm: SCHEMA_VIOLATION), the scenario (named or
inline: schema, entity and contact counts, every model read through the ModelLibrary's path
rules and scanned as URDF, links, joints and collision pairs, surfaces' entities and links),
then the posture (unknown contacts, a surface used twice, a contact whose surfaces cannot
meet). The time limit a request asks (options.time_limit_s, default 10 s) is clamped to
``max_solve_time_s``.

The same request again (``request_id`` and ``motion`` aside) gets the posture solved for it
before, from the last ``result_cache_size`` solved results (default RESULT_CACHE_SIZE), without a
second solve: so the planner's lazy motions (the child's request again, with its ``motion``)
cost the motion only.

Nothing a request contains can crash the service: unexpected exceptions become INTERNAL_ERROR.
"""
from __future__ import annotations

import collections
import hashlib
import json
import logging
import math
import os
import threading
import time
import traceback
import weakref
from pathlib import Path
from typing import Callable

from .core import ModelLibrary, PostureGenerator, RequestError, System
from .core import errors
from .core.generator import DEFAULT_OPTIONS
from .core.limits import Limits, check_values, scan_scenario
from .core.schemas import validate
from .motion import MotionOptions, MotionPlanner, PostureState

DEFAULT_MAX_REQUEST_BYTES = 1_000_000
DEFAULT_CACHE_SIZE = 8
# Posture results kept per request (its text without request_id and motion): the planner asks
# for a child's motion only when it enters the child (lazy motions, contact_planner run.py), by
# sending the child's request again with its `motion`; the posture is then this one, not solved
# twice. A batch of a large scene has tens of children; 256 results are a few MB. The node's
# result_cache_size parameter; 0: every request is solved.
RESULT_CACHE_SIZE = 256
DEFAULT_MAX_SOLVE_TIME_S = 60.0
DEFAULT_MAX_QUEUED_REQUESTS = 4
DEFAULT_SERVICE_QUEUE_DEPTH = 100
MAX_MESSAGE_CHARS = 2000
BUSY = "BUSY"  # the node holds as many requests as it takes; shared with the planner

# The problem-size caps, as node parameters of both nodes: (name, description, low, high).
# Defaults are Limits()'s. Shared so that the two nodes declare them alike.
LIMIT_PARAMETERS = (
    ("max_json_depth", "Deepest nesting of the request JSON (objects and arrays); deeper "
     "requests get REQUEST_TOO_LARGE.", 4, 500),
    ("max_entities", "Most entities a scenario (named or inline) may have; more: "
     "PROBLEM_TOO_LARGE.", 1, 10_000),
    ("max_links", "Most URDF links of all entities together; more: PROBLEM_TOO_LARGE.",
     1, 1_000_000),
    ("max_joints", "Most movable joints of all entities together (a floating entity's "
     "free-flyer counts as one); more: PROBLEM_TOO_LARGE.", 1, 100_000),
    ("max_contacts", "Most candidate contacts a scenario may have; more: PROBLEM_TOO_LARGE.",
     1, 100_000),
    ("max_collision_pairs", "Most pairs of collision elements a posture solve may check (an "
     "upper bound: pairs on one rigid body, between world-fixed bodies or across one joint "
     "are not counted); more: PROBLEM_TOO_LARGE.", 1, 100_000_000),
)

_log = logging.getLogger(__name__)

_CONSTANTS = ("-Infinity", "Infinity", "NaN")


# --------------------------------------------------------------------------------------------
# Where relative directories are resolved (shared with the planner's node)
# --------------------------------------------------------------------------------------------
ROOT_ENV = "CONTACT_PLANNING_ROOT"


def project_root() -> Path:
    """The directory that relative model/scenario directories are resolved against.

    $CONTACT_PLANNING_ROOT (set by env.sh) if set; else the repository this module runs from
    (a checkout, or a colcon --symlink-install of it) when it has a config/ directory; else the
    current directory.
    """
    env = os.environ.get(ROOT_ENV)
    if env:
        return Path(env).expanduser().resolve()
    checkout = Path(__file__).resolve().parents[2]
    if (checkout / "config").is_dir():
        return checkout
    return Path.cwd().resolve()


def resolve_dirs(dirs) -> list:
    """Absolute paths of `dirs` (strings; relative ones against project_root(); '~' expanded)."""
    root = project_root()
    out = []
    for d in dirs:
        if not isinstance(d, str) or not d.strip():
            continue
        path = Path(d.strip()).expanduser()
        out.append(str(path if path.is_absolute() else (root / path).resolve()))
    return out


# --------------------------------------------------------------------------------------------
# JSON text -> dict, strictly (shared with the planner's service)
# --------------------------------------------------------------------------------------------
def parse_json_request(text, max_bytes: int, field: str = "problem_json",
                       max_depth: int = Limits.max_json_depth):
    """Parse a request's JSON text: size limit, strict JSON (no NaN/Infinity), nesting depth,
    an object.

    Raises RequestError: REQUEST_TOO_LARGE (bytes, or nesting deeper than `max_depth`, naming
    the path), INVALID_JSON (with line and column), NOT_FINITE (NaN, Infinity, or a number too
    large for a double, naming the JSON path and position).
    """
    if not isinstance(text, str):
        raise RequestError(errors.INVALID_JSON, field, "must be a JSON string")
    size = len(text.encode("utf-8", errors="surrogatepass"))
    if max_bytes and size > max_bytes:
        raise RequestError(errors.REQUEST_TOO_LARGE, field,
                           f"request is {size} bytes, the limit is {max_bytes} bytes")
    if not text.strip():
        raise RequestError(errors.INVALID_JSON, field, "empty request: expected a JSON object")
    try:
        # NaN / Infinity / -Infinity are not JSON (RFC 8259) but Python accepts them: they are
        # parsed to a marker float here and reported below with their path and position.
        value = json.loads(text, parse_constant=lambda name: float("nan") if name == "NaN"
                           else float(name.replace("Infinity", "inf")))
    except json.JSONDecodeError as exc:
        raise RequestError(errors.INVALID_JSON, field,
                           f"not valid JSON: {exc.msg} at line {exc.lineno} column {exc.colno} "
                           f"(char {exc.pos})") from None
    except RecursionError:
        raise RequestError(errors.REQUEST_TOO_LARGE, field,
                           f"nested too deeply (the limit is {max_depth} levels)") from None
    except ValueError as exc:
        if "digits" in str(exc):  # an integer literal of thousands of digits
            raise RequestError(errors.NOT_FINITE, field,
                               "an integer literal is far beyond the double range") from None
        raise RequestError(errors.INVALID_JSON, field, f"not valid JSON: {exc}") from None
    deep = _too_deep(value, max_depth)
    if deep is not None:
        raise RequestError(errors.REQUEST_TOO_LARGE, deep or "(root)",
                           f"nested more than {max_depth} levels deep (max_json_depth)")
    path = _first_non_finite(value, "")
    if path is not None:
        where = _constant_position(text)
        where = f" at line {where[0]} column {where[1]}" if where else ""
        raise RequestError(errors.NOT_FINITE, path or "(root)",
                           f"non-finite number{where}: JSON numbers must be finite "
                           "(NaN, Infinity and numbers beyond the double range are refused)")
    if not isinstance(value, dict):
        raise RequestError(errors.SCHEMA_VIOLATION, "(root)",
                           f"expected a JSON object, got {type(value).__name__}")
    return value


def _too_deep(value, max_depth):
    """Path of the first container nested deeper than max_depth, else None."""
    stack = [(value, "", 1)]
    while stack:
        item, where, depth = stack.pop()
        if isinstance(item, (dict, list)):
            if depth > max_depth:
                return where
            pairs = item.items() if isinstance(item, dict) else enumerate(item)
            stack.extend((v, f"{where}/{k}" if where else str(k), depth + 1)
                         for k, v in pairs if isinstance(v, (dict, list)))
    return None


_DOUBLE_MAX = 1.7976931348623157e308


def _first_non_finite(value, path):
    """JSON-pointer-like path ('weights/torque') of the first non-finite number (NaN,
    infinities, integers beyond the double range), else None."""
    stack = [(value, path)]
    while stack:
        item, where = stack.pop()
        if isinstance(item, float):
            if not math.isfinite(item):
                return where
        elif isinstance(item, int) and not isinstance(item, bool):
            if abs(item) > _DOUBLE_MAX:
                return where
        elif isinstance(item, dict):
            stack.extend((v, f"{where}/{k}" if where else str(k))
                         for k, v in reversed(list(item.items())))
        elif isinstance(item, list):
            stack.extend((v, f"{where}/{i}" if where else str(i))
                         for i, v in reversed(list(enumerate(item))))
    return None


def _constant_position(text):
    """(line, column) of the first NaN/Infinity token or overflowing number outside strings."""
    i, n, in_string = 0, len(text), False
    while i < n:
        c = text[i]
        if in_string:
            if c == "\\":
                i += 2
                continue
            if c == '"':
                in_string = False
        elif c == '"':
            in_string = True
        elif c in "-NI0123456789":
            if any(text.startswith(tok, i) for tok in _CONSTANTS):
                return _line_col(text, i)
            j = i
            while j < n and text[j] in "+-0123456789.eE":
                j += 1
            if j > i:
                try:
                    if not math.isfinite(float(text[i:j])):
                        return _line_col(text, i)
                except ValueError:
                    pass
                i = j
                continue
        i += 1
    return None


def _line_col(text, index):
    line = text.count("\n", 0, index) + 1
    return line, index - (text.rfind("\n", 0, index) + 1) + 1


def canonical_json(value) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)


# --------------------------------------------------------------------------------------------
# The service
# --------------------------------------------------------------------------------------------
INLINE_COMPILE_AFTER = 3   # requests of one inline system before its model is compiled


class PostureService:
    """SolvePosture without ROS. One instance per node; `handle` is thread-safe (serialised)."""

    def __init__(self, model_dirs, scenario_dirs, max_request_bytes=DEFAULT_MAX_REQUEST_BYTES,
                 cache_size=DEFAULT_CACHE_SIZE, limits: Limits | None = None,
                 max_solve_time_s: float = DEFAULT_MAX_SOLVE_TIME_S,
                 result_cache_size: int = RESULT_CACHE_SIZE):
        self.library = ModelLibrary(model_dirs=list(model_dirs), scenario_dirs=list(scenario_dirs))
        self.max_request_bytes = int(max_request_bytes)
        self.cache_size = max(1, int(cache_size))
        self.limits = limits or Limits()
        self.max_solve_time_s = float(max_solve_time_s)
        self.result_cache_size = max(0, int(result_cache_size))
        self._generators: collections.OrderedDict = collections.OrderedDict()
        # one MotionPlanner per cached System (kept while its System is)
        self._motion_planners: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._results: collections.OrderedDict = collections.OrderedDict()  # digest -> JSON
        self._lock = threading.Lock()
        self.stats = collections.Counter()

    # --- public --------------------------------------------------------------------------------
    def handle(self, problem_json):
        """(success, error_code, message, result_json); see the module docstring."""
        with self._lock:
            try:
                request = parse_json_request(problem_json, self.max_request_bytes,
                                             max_depth=self.limits.max_json_depth)
                validate(request, "solve_posture_request")
                check_values(request)
                generator = self._generator_for(request)
                clamped = self._clamp_time_limit(request)
                digest = _posture_digest(request)
                cached = self._cached(digest, request)
                result = cached if cached is not None else generator.solve(request)
                if "motion" in request and result.get("status") == "solved":
                    result["motion"] = self._motion(generator.system, request, result)
                text = self._dump_result(result)
                if cached is None:
                    self._keep(digest, result, text)
            except RequestError as exc:
                self.stats["refused"] += 1
                self.stats[exc.code] += 1
                return False, exc.code, _message(exc), ""
            except Exception as exc:  # never let a request crash the node
                self.stats["internal_error"] += 1
                _log.error("internal error while solving a posture request:\n%s",
                           traceback.format_exc())
                return (False, errors.INTERNAL_ERROR,
                        _truncate(f"internal error: {type(exc).__name__}: {exc}"), "")
            self.stats["solved" if result.get("status") == "solved" else "not_solved"] += 1
            message = f"status {result.get('status')}"
            if clamped is not None:
                message += (f" (options/time_limit_s {clamped:g} s clamped to "
                            f"max_solve_time_s = {self.max_solve_time_s:g} s)")
            return True, "", message, text

    def handle_motion(self, request_json):
        """PlanMotion: (success, error_code, message, motion_json) for two postures."""
        with self._lock:
            try:
                request = parse_json_request(request_json, self.max_request_bytes,
                                             field="request_json",
                                             max_depth=self.limits.max_json_depth)
                validate(request, "plan_motion_request")
                for side in ("from", "to"):   # a whole result may be given: its own motion
                    request[side].pop("motion", None)   # is not read (nor its nanoseconds)
                check_values(request)
                contacts = sorted({c["id"] for side in ("from", "to")
                                   for c in request[side]["contacts"]})
                system = self._generator_for({**request, "contacts": contacts}).system
                planner = self._motion_planner(system)
                options = MotionOptions.from_dict(request.get("options"), "options")
                start = PostureState.from_result(system, request["from"], "from")
                goal = PostureState.from_result(system, request["to"], "to")
                motion = planner.plan(start, goal, options)
                text = self._dump_result(motion)
            except RequestError as exc:
                self.stats["refused"] += 1
                return False, exc.code, _message(exc), ""
            except Exception as exc:  # never let a request crash the node
                _log.error("internal error while planning a motion:\n%s", traceback.format_exc())
                return (False, errors.INTERNAL_ERROR,
                        _truncate(f"internal error: {type(exc).__name__}: {exc}"), "")
            return True, "", f"motion {motion['status']}: {motion['message']}", text

    def _cached(self, digest, request):
        """The result solved before for the same request (result_cache_size; a solve is a
        function of its request, seeds included), with this request's id; None if none."""
        text = self._results.get(digest)
        if text is None:
            return None
        self._results.move_to_end(digest)
        self.stats["result_cache_hits"] += 1
        result = json.loads(text)
        result["request_id"] = str(request.get("request_id", ""))
        return result

    def _keep(self, digest, result, text):
        """Remember a solved result by its response's JSON text (made again without the motion,
        when it has one). Only solved postures are kept: a request refused for want of time
        gets its own attempt again."""
        if result.get("status") != "solved" or not self.result_cache_size:
            return
        if "motion" in result:
            text = self._dump_result({k: v for k, v in result.items() if k != "motion"})
        self._results[digest] = text
        while len(self._results) > self.result_cache_size:
            self._results.popitem(last=False)

    def _motion_planner(self, system) -> MotionPlanner:
        planner = self._motion_planners.get(system)
        if planner is None:
            planner = self._motion_planners[system] = MotionPlanner(system)
        return planner

    def _motion(self, system, request, result) -> dict:
        """The motion from the request's `motion.from` posture to the solved one."""
        spec = request["motion"]
        planner = self._motion_planner(system)
        options = MotionOptions.from_dict(spec.get("options"), "motion/options")
        start = PostureState.from_result(system, spec["from"], "motion/from")
        goal = PostureState.from_result(system, result, "result")
        return planner.plan(start, goal, options, margin=result["collision"]["margin"])

    def cached_systems(self) -> list:
        with self._lock:
            return list(self._generators)

    # --- internals -----------------------------------------------------------------------------
    def _clamp_time_limit(self, request):
        """Cap options.time_limit_s (or the default) at max_solve_time_s; the value the request
        asked for if it was clamped, else None."""
        options = dict(request.get("options") or {})
        explicit = "time_limit_s" in options
        asked = float(options.get("time_limit_s", DEFAULT_OPTIONS["time_limit_s"]))
        if asked <= self.max_solve_time_s:
            return None
        options["time_limit_s"] = self.max_solve_time_s
        request["options"] = options
        return asked if explicit else None

    def _generator_for(self, request) -> PostureGenerator:
        """The PostureGenerator of the request's scenario (cached), after the static checks of
        the scenario and of the request's posture (CONTRADICTORY_POSTURE before the System is
        built, so that the posture's contact is named rather than the scenario's)."""
        if "system" in request:
            scenario = request["system"]
            # Already checked as part of the request (its `system` refers to the scenario
            # schema); checked again on its own so that a message names `system/...` even if
            # the request schema changes. Model paths are resolved by the ModelLibrary: only
            # relative paths inside the configured model directories.
            validate(scenario, "scenario", where="system")
            key = ("system", hashlib.sha256(canonical_json(scenario).encode()).hexdigest())
        else:
            key = ("scenario", request["scenario"])
            scenario = None
        cached = self._generators.get(key)
        if cached is not None:
            self._generators.move_to_end(key)
            self.stats["cache_hits"] += 1
            generator, shape = cached
            shape.check_posture(generator.system.scenario, request["contacts"], "contacts")
            return generator
        self.stats["cache_misses"] += 1
        prefix = "system/" if "system" in request else ""
        if scenario is None:
            scenario = self.library.load_scenario(request["scenario"])
        # sizes and structure from a plain reading of the URDFs, before Pinocchio builds anything
        shape = scan_scenario(scenario, self.library, self.limits, prefix)
        shape.check_posture(scenario, request["contacts"], "contacts")
        system = _with_field_prefix(lambda: System(scenario, self.library), prefix.rstrip("/"))
        # Compiled derivatives (core/compiled.py): a scenario file's model at once, an inline
        # system's once it comes back, so that one-off systems do not each start a compile.
        generator = PostureGenerator(system, compile_after=INLINE_COMPILE_AFTER if prefix else 1)
        self._generators[key] = (generator, shape)
        while len(self._generators) > self.cache_size:
            self._generators.popitem(last=False)
        return generator

    @staticmethod
    def _dump_result(result) -> str:
        try:
            return json.dumps(result, allow_nan=False)
        except ValueError:
            path = _first_non_finite(result, "")
            raise RequestError(errors.INTERNAL_ERROR, f"result/{path}",
                               "the solver produced a non-finite number") from None


def _posture_digest(request) -> str:
    """The key of a request's result: the request without its request_id and motion."""
    posture = {k: v for k, v in request.items() if k not in ("request_id", "motion")}
    return hashlib.sha256(canonical_json(posture).encode()).hexdigest()


def _with_field_prefix(build, prefix):
    """Run build(); RequestErrors about an inline system get their field prefixed 'system/'."""
    try:
        return build()
    except RequestError as exc:
        if prefix and exc.field and not exc.field.startswith(prefix + "/"):
            raise RequestError(exc.code, f"{prefix}/{exc.field}", exc.message) from None
        raise


def _truncate(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    suffix = " ... (truncated)"
    return text if len(text) <= limit else text[:limit - len(suffix)] + suffix


def _message(exc: RequestError) -> str:
    """'<field>: <message>', at most MAX_MESSAGE_CHARS characters (a schema message may quote
    a whole oversized value)."""
    field = _truncate(exc.field, 300)
    return _truncate(f"{field}: {exc.message}" if field else exc.message)


def error_message(exc: RequestError) -> str:
    """The response message of a refused request (shared with the planner)."""
    return _message(exc)


# --------------------------------------------------------------------------------------------
# Admission: one solver thread, a bounded queue, BUSY beyond it
# --------------------------------------------------------------------------------------------
def request_id_of(text) -> str:
    """The request_id of a request's JSON text ("" if it has none or is not a JSON object)."""
    try:
        value = json.loads(text)
    except (TypeError, ValueError, RecursionError):
        return ""
    rid = value.get("request_id") if isinstance(value, dict) else None
    return rid if isinstance(rid, str) else ""


class SolveQueue:
    """Requests solved one at a time by a thread of its own, in the order they came.

    ``submit(text, on_done)`` takes a request when fewer than ``1 + max_queued`` are held (the
    one being solved and those waiting), else raises RequestError BUSY at once; ``on_done`` is
    later called, in the solver thread, with ``solve(text)``'s outcome (``submit(text, on_done,
    handle)`` runs ``handle`` instead: a PlanMotion request waits in the same line). So the node's executor
    stays free while a solve runs: it takes every request as it arrives (none piles up in the
    middleware, where a full history drops requests unanswered), refuses the excess at once, and
    answers health requests (:meth:`status`).
    """

    def __init__(self, solve: Callable[[str], tuple], max_queued: int = DEFAULT_MAX_QUEUED_REQUESTS,
                 clock: Callable[[], float] = time.monotonic):
        self._solve = solve
        self.max_queued = max(0, int(max_queued))
        self._clock = clock
        # (request_id, text, on_done, handle)
        self._waiting: collections.deque = collections.deque()
        self._solving = None  # (request_id, started)
        self._cond = threading.Condition()
        self._stopping = False
        self.answered = 0
        self.busy = 0
        self._thread = threading.Thread(target=self._work, name="posture-solver", daemon=True)
        self._thread.start()

    def submit(self, text, on_done: Callable[[tuple], None],
               handle: Callable[[str], tuple] | None = None) -> None:
        rid = request_id_of(text)
        with self._cond:
            held = len(self._waiting) + (self._solving is not None)
            if held >= 1 + self.max_queued or self._stopping:
                self.busy += 1
                raise RequestError(BUSY, "(root)",
                                   f"this posture generator holds {held} request(s), the most it "
                                   f"takes (one solving, max_queued_requests = "
                                   f"{self.max_queued} waiting); retry later or elsewhere")
            self._waiting.append((rid, text, on_done, handle or self._solve))
            self._cond.notify()

    def status(self) -> dict:
        """What the generator holds: {solving, solving_for_s, queued, max_queued, answered,
        busy}."""
        with self._cond:
            solving, started = self._solving or ("", None)
            return {"solving": solving,
                    "solving_for_s": 0.0 if started is None else self._clock() - started,
                    "queued": [item[0] for item in self._waiting],
                    "max_queued": self.max_queued, "answered": self.answered,
                    "busy": self.busy}

    def stop(self, timeout: float = 1.0) -> None:
        """Take no more requests; the solve under way ends on its own (the thread is a daemon)."""
        with self._cond:
            self._stopping = True
            self._cond.notify_all()
        self._thread.join(timeout)

    def _work(self):
        while True:
            with self._cond:
                while not self._waiting and not self._stopping:
                    self._cond.wait()
                if self._stopping:
                    return
                rid, text, on_done, handle = self._waiting.popleft()
                self._solving = (rid, self._clock())
            try:
                outcome = handle(text)
            except Exception as exc:  # solve() answers every request itself; never lose one
                _log.error("posture solve failed:\n%s", traceback.format_exc())
                outcome = (False, errors.INTERNAL_ERROR,
                           _truncate(f"internal error: {type(exc).__name__}: {exc}"), "")
            with self._cond:
                self._solving = None
                self.answered += 1
            on_done(outcome)
