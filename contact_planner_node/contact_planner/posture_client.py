"""PostureSolver over ROS: every posture request goes to a SolvePosture service.

Discovery: the services given (``services``) or, when none is given, every service of type
``contact_planning_interfaces/srv/SolvePosture`` on the graph, looked up again while a batch
runs (at most every ``_NAMES_REFRESH_S``), so a generator started later joins in at once and
one that leaves the graph is dropped.

Dispatch: the requests of one batch (the children of one expansion) are spread over the usable
services and run concurrently: each service gets at most ``max_in_flight_per_service`` requests
at a time, counted over every plan the node runs (a posture generator solves one request at a
time; queueing more at one service would only make the call timeouts meaningless), the least
loaded service first, ties to the one used longest ago. A lazy motion's request (the child's
request again, run.py's SearchRun.enter) goes to the service that solved the child when that one
is usable and has room: its result cache answers with the posture, so only the motion is
computed (elsewhere, the posture is solved again first).

Health: every generator answers ``<service>/health`` (GeneratorHealth) from its executor while
its solver thread works, listing the request it solves and those waiting. A generator is
*suspect* from the moment it leaves a health request unanswered for ``health_timeout_s`` or a
call to it times out (``call_timeout_s``), until it answers a health request: no request is
sent to a suspect generator, and it is asked again every ``health_interval_s`` while batches
run. A generator with a call running longer than ``health_interval_s`` is asked as often, so
that

* a generator that stopped answering (killed, frozen) is found within about
  ``health_interval_s + health_timeout_s``: its calls go to another usable generator at once (with
  none, they wait for their answer until ``call_timeout_s``), and later batches and plans leave
  it out until it answers: a dead generator costs one health timeout, not a call timeout per
  batch;
* a request that the generator, alive, does not hold in two answers in a row (the request or its
  response was lost on the way) is sent again at once rather than after the call timeout (a
  generator that loses ``_MAX_LOSSES`` requests of a batch is left out of the batch).

A generator offering no health service is still used; after a timeout it is left out for
``quarantine_s`` instead.

Other faults:

* A call that fails in transport, or whose service leaves the graph, is re-sent to another
  service, and that service is left out for the rest of the batch.
* A response BUSY (the generator holds all the requests it takes: other clients use it too) puts
  the request back in line; that generator is left out for a back-off (``_BUSY_BACKOFF_S``,
  doubling while it stays busy). A request refused BUSY for longer than ``call_timeout_s``
  ends the batch as below.
* When no usable service remains for ``discovery_timeout_s`` (none on the graph, all suspect or
  left out), the batch raises SolverUnavailable naming each service and why: the plan ends
  with status solver_error.
* Any other response with success=false (the service refused the request) is the child's
  result ``{"status": "solver_error", "error_code", "message"}``: the child is infeasible, the
  search goes on; the refusal is kept (``PlanSolver.refusals``) so that the plan can say why.

Every fault of a plan's calls is noted in ``PlanSolver.faults`` (the plan's ``solver_faults``).

Cancellation: ``solve_many(requests, cancelled)`` polls ``cancelled()`` every ``_POLL_S`` and
raises :class:`~contact_planner.core.solver_interface.Cancelled` at once: the plan answers
without waiting for the running solves. Their late replies are ignored, but each abandoned call
still counts against its service's load until it answers (or its call timeout passes, which
makes the service suspect, or the generator no longer holds it), so the next batches do not
queue behind a generator that is still busy with an abandoned solve.

``solve_many`` blocks its caller; it must not run in an executor thread the client futures need
(the node runs plans in threads of their own).
"""
from __future__ import annotations

import itertools
import json
import threading
import time
from collections import OrderedDict, deque
from dataclasses import dataclass

from contact_planning_interfaces.srv import GeneratorHealth, SolvePosture
from posture_generator.posture_generator_node import service_qos
from posture_generator.service_core import BUSY, DEFAULT_SERVICE_QUEUE_DEPTH

from .core.solver_interface import Cancelled, SolverUnavailable, repeated_request_id

SOLVE_POSTURE_TYPE = "contact_planning_interfaces/srv/SolvePosture"
_POLL_S = 0.05
_NAMES_REFRESH_S = 0.25
_BUSY_BACKOFF_S = (0.25, 4.0)  # first and longest back-off after a BUSY answer
_LOST_GRACE_S = 0.5  # a health answer counts against a call only if asked this long after it
_MAX_LOSSES = 3  # a service that lost this many requests of a batch is left out of it
MAX_FAULTS = 100  # faults noted per plan
_SOLVED_AT_KEPT = 4096  # request ids remembered with the service that answered them


def health_service_name(service: str) -> str:
    """The GeneratorHealth service beside a SolvePosture service."""
    return service.rstrip("/") + "/health"


def solver_error_result(request: dict, code: str, message: str) -> dict:
    return {"status": "solver_error", "request_id": str(request.get("request_id", "")),
            "error_code": code, "message": message}


@dataclass
class _Call:
    service: str
    future: object
    sent: float
    deadline: float
    request_id: str = ""
    misses: int = 0  # health answers in a row that did not list the request
    checked: float = 0.0  # send time of the last health answer compared with the call


@dataclass
class _Generator:
    """What the planner knows of one posture service's health (shared by all plans)."""

    suspect: str = ""  # why it is suspect ("" = it is not)
    suspect_until: float = float("inf")  # a generator without a health service: quarantine end
    ping: object = None  # the health request in flight
    ping_sent: float = 0.0
    last_ping: float = -1e9
    held: tuple = (-1e9, frozenset())  # (when the last answered health request was sent, ids)
    busy_until: float = 0.0
    busy_backoff: float = _BUSY_BACKOFF_S[0]
    health_client: object = None


class PlanSolver:
    """The PostureSolver one plan uses: the node's shared solver with this plan's cancel flag.
    Remembers the first refusals (success=false responses) for the plan's message, and the
    faults of its calls (``faults``: service, fault, request_id, time_s since the plan
    started)."""

    MAX_REFUSALS = 5

    def __init__(self, shared: "ServicePostureSolver", cancelled=None):
        self.shared = shared
        self.cancelled = cancelled
        self.refusals: list = []
        self.faults: list = []
        self._started = time.monotonic()

    def solve_many(self, requests: list, abandon_if=None) -> list:
        results = self.shared.solve_many(requests, self.cancelled, self._note_fault, abandon_if)
        for result in results:
            if isinstance(result, dict) and result.get("error_code") and \
                    len(self.refusals) < self.MAX_REFUSALS:
                self.refusals.append(result["message"])
        return results

    def concurrency(self) -> int:
        """The generators that can take a request now (the search's speculative expansion,
        run.py's SearchRun.enter_expanding, needs two)."""
        return self.shared.concurrency()

    def _note_fault(self, service: str, fault: str, request_id: str):
        if len(self.faults) < MAX_FAULTS:
            self.faults.append({"service": service, "fault": fault, "request_id": request_id,
                                "time_s": round(time.monotonic() - self._started, 3)})


class ServicePostureSolver:
    def __init__(self, node, services=(), call_timeout_s=60.0, discovery_timeout_s=10.0,
                 callback_group=None, max_in_flight_per_service=1, stop_event=None,
                 quarantine_s=30.0, health_interval_s=1.0, health_timeout_s=3.0,
                 queue_depth=DEFAULT_SERVICE_QUEUE_DEPTH):
        self.node = node
        self.services = [s for s in services if s]
        self.call_timeout_s = float(call_timeout_s)
        self.discovery_timeout_s = float(discovery_timeout_s)
        self.quarantine_s = float(quarantine_s)
        self.health_interval_s = float(health_interval_s)
        self.health_timeout_s = float(health_timeout_s)
        self.callback_group = callback_group
        self.max_in_flight = max(1, int(max_in_flight_per_service))
        self.stop_event = stop_event or threading.Event()
        # Every client of a service receives the responses to all its clients and drops the
        # others' when it takes them: a history of rclpy's default 10 loses this node's own
        # response when other clients' burst of BUSY answers arrives at once.
        self._qos = service_qos(queue_depth)
        self._clients: dict = {}
        self._generators: dict = {}  # service name -> _Generator
        self._load: dict = {}  # service name -> requests in flight (all batches, all plans)
        self._stale: list = []  # abandoned calls still counted in their service's load
        self._turn = itertools.count()
        self._last_used: dict = {}
        self._names = (-1e9, [])  # (when, names) of the last graph lookup
        self._solved_at: OrderedDict = OrderedDict()  # request_id -> service that answered it
        self._lock = threading.RLock()
        self.calls = 0
        self.failures = 0
        self.abandoned = 0

    def for_plan(self, cancelled=None) -> PlanSolver:
        return PlanSolver(self, cancelled)

    # ------------------------------------------------------------------ discovery
    def service_names(self, max_age_s: float = 0.0) -> list:
        """The configured services, or the SolvePosture services on the graph (sorted)."""
        if self.services:
            return list(self.services)
        now = time.monotonic()
        with self._lock:
            when, names = self._names
            if now - when <= max_age_s:
                return list(names)
        names = sorted(name for name, types in self.node.get_service_names_and_types()
                       if SOLVE_POSTURE_TYPE in types)
        with self._lock:
            self._names = (now, names)
        return list(names)

    def _client(self, name):
        with self._lock:
            client = self._clients.get(name)
            if client is None:
                client = self.node.create_client(SolvePosture, name, qos_profile=self._qos,
                                                 callback_group=self.callback_group)
                self._clients[name] = client
                self._load.setdefault(name, 0)
                self._generators[name] = _Generator(health_client=self.node.create_client(
                    GeneratorHealth, health_service_name(name), qos_profile=self._qos,
                    callback_group=self.callback_group))
            return client

    def _generator(self, name) -> _Generator:
        self._client(name)
        return self._generators[name]

    def ready_services(self, names=None) -> list:
        names = self.service_names() if names is None else names
        return [name for name in names if self._client(name).service_is_ready()]

    def concurrency(self) -> int:
        """How many generators are ready and usable (each solves one request at a time)."""
        now = time.monotonic()
        return sum(1 for s in self.ready_services(self.service_names(_NAMES_REFRESH_S))
                   if self._usable(s, now))

    def load(self) -> dict:
        """Requests in flight per service (abandoned ones included)."""
        with self._lock:
            return dict(self._load)

    def suspects(self) -> dict:
        """Service -> why it is suspect, for the services that are."""
        with self._lock:
            return {s: g.suspect for s, g in self._generators.items() if g.suspect}

    quarantined = suspects  # the name of earlier releases

    # ------------------------------------------------------------------ PostureSolver
    def solve_many(self, requests: list, cancelled=None, note_fault=None,
                   abandon_if=None) -> list:
        """The results in the order of the requests; with ``abandon_if``, as soon as the first
        request's result makes it true, the others still unanswered are abandoned (None)."""
        requests = list(requests)
        results = [None] * len(requests)
        if not requests:
            return results
        payloads = [json.dumps(r, allow_nan=False) for r in requests]
        ids = [str(r.get("request_id", "")) for r in requests]
        pending = deque(range(len(requests)))
        in_flight: dict = {}  # index -> _Call
        excluded: dict = {}  # service -> why it was left out of this batch
        first_busy: dict = {}  # index -> when it was first answered BUSY
        losses: dict = {}  # service -> requests it lost in this batch
        done = threading.Condition()
        unusable_since = None

        def notify(_future):
            with done:
                done.notify_all()

        def fault(index, service, kind, why, retry=True):
            self.failures += kind != "busy"
            if note_fault is not None:
                note_fault(service, kind, ids[index])
            self.node.get_logger().warning(
                f"posture request {ids[index]}: {service} {why}"
                + ("; sending it again, to another service if one is usable" if retry else ""))
            pending.appendleft(index)

        try:
            while pending or in_flight:
                if (cancelled is not None and cancelled()) or self.stop_event.is_set():
                    raise Cancelled("the plan was cancelled" if not self.stop_event.is_set()
                                    else "the planner is shutting down")
                now = time.monotonic()
                names = self.service_names(_NAMES_REFRESH_S)
                ready = [s for s in self.ready_services(names) if s not in excluded]
                starving = bool(pending) and not in_flight and \
                    not any(self._usable(s, now) for s in ready)
                # a suspect generator is asked at once when nothing else can take the work
                self._check_health(now, notify, names, in_flight.values(),
                                   (unusable_since or now) if starving else None)
                self._reap_stale(now)
                usable = [s for s in ready if self._usable(s, now)]
                if pending and not in_flight and not usable:
                    busy = [s for s in ready if self._generators[s].busy_until > now
                            and not self._generators[s].suspect]
                    if busy:
                        unusable_since = None
                        waited = now - min(first_busy.get(i, now) for i in pending)
                        if waited > self.call_timeout_s:
                            raise SolverUnavailable(
                                f"every posture service answered {BUSY} for {waited:.0f} s: "
                                + ", ".join(busy))
                    else:
                        unusable_since = now if unusable_since is None else unusable_since
                        # long enough for a suspect to answer the health request sent then
                        limit = max(self.discovery_timeout_s, self.health_timeout_s
                                    if self.suspects() else 0.0)
                        if now - unusable_since > limit:
                            raise SolverUnavailable(self._unavailable(names, ready, excluded))
                else:
                    unusable_since = None
                while pending:
                    service = self._pick(usable, now, self._where_solved(ids[pending[0]]))
                    if service is None:
                        break
                    index = pending.popleft()
                    in_flight[index] = self._send(service, payloads[index], ids[index], notify)
                with done:
                    if not any(call.future.done() for call in in_flight.values()):
                        done.wait(_POLL_S)
                now = time.monotonic()
                usable_elsewhere = lambda s: any(u != s and self._usable(u, now)  # noqa: E731
                                                 for u in ready)
                for index, call in list(in_flight.items()):
                    service = call.service
                    if call.future.done():
                        del in_flight[index]
                        self._release(service)
                        try:
                            response = call.future.result()
                        except Exception as exc:  # transport failure
                            excluded[service] = f"failed: {type(exc).__name__}: {exc}"
                            fault(index, service, "failed", excluded[service])
                            continue
                        self._answered(service)
                        if not response.success and response.error_code == BUSY:
                            first_busy.setdefault(index, now)
                            self._busy(service, now)
                            fault(index, service, "busy", "answered BUSY")
                            continue
                        self._not_busy(service)
                        results[index] = _result_of(requests[index], response)
                        self._remember(ids[index], service)
                        if index == 0 and abandon_if is not None and abandon_if(results[0]):
                            return results   # (the calls in flight are abandoned: finally)
                    elif now > call.deadline:
                        del in_flight[index]
                        self._drop(call)
                        why = f"timed out after {self.call_timeout_s:g} s"
                        self._suspect(service, why, now)
                        fault(index, service, "timed_out", why)
                    elif service not in names:
                        # the service left the graph while our call was in flight
                        del in_flight[index]
                        self._drop(call)
                        excluded[service] = "disappeared from the graph"
                        fault(index, service, "left_graph", excluded[service])
                    elif self._generators[service].suspect and usable_elsewhere(service):
                        # its generator stopped answering: abandon the call (its load is
                        # counted until it answers) and send the request elsewhere
                        del in_flight[index]
                        self._abandon(call)
                        fault(index, service, "not_answering", self._generators[service].suspect)
                    elif self._lost(call):
                        del in_flight[index]
                        self._drop(call)
                        losses[service] = losses.get(service, 0) + 1
                        if losses[service] >= _MAX_LOSSES:  # it keeps losing them: not here
                            excluded[service] = f"lost {losses[service]} requests"
                        fault(index, service, "lost", "does not hold the request any more "
                              "(two health answers in a row): the request or its response "
                              "was lost")
        finally:
            # cancelled, shutting down or failed: the calls still running are abandoned; their
            # replies are ignored, their load is counted until they answer (see _reap_stale)
            for call in in_flight.values():
                self._abandon(call)
        return results

    # ------------------------------------------------------------------ dispatch
    def _usable(self, service, now) -> bool:
        """Healthy (not suspect) and not backing off after a BUSY answer."""
        with self._lock:
            generator = self._generator(service)
            if generator.suspect and now >= generator.suspect_until:
                self._clear_suspect(service, "its quarantine ended")
            return not generator.suspect and generator.busy_until <= now

    def _pick(self, usable, now, preferred=None):
        """``preferred`` if it is usable and has room, else the least loaded usable service
        with room, ties to the one used longest ago."""
        with self._lock:
            candidates = [s for s in usable if self._load.get(s, 0) < self.max_in_flight]
            if not candidates:
                return None
            service = preferred if preferred in candidates else min(
                candidates, key=lambda s: (self._load.get(s, 0), self._last_used.get(s, -1)))
            self._load[service] = self._load.get(service, 0) + 1
            self._last_used[service] = next(self._turn)
            return service

    def _where_solved(self, request_id):
        """For a lazy motion's request, the service that solved the child it repeats (its
        result cache has the posture: no second solve), if known."""
        repeated = repeated_request_id(request_id)
        with self._lock:
            return None if repeated is None else self._solved_at.get(repeated)

    def _remember(self, request_id, service):
        with self._lock:
            self._solved_at[request_id] = service
            while len(self._solved_at) > _SOLVED_AT_KEPT:
                self._solved_at.popitem(last=False)

    def _unavailable(self, names, ready, excluded) -> str:
        """Why no posture service can take a request: each service named, with its reason."""
        if not names:
            where = (", ".join(self.services) if self.services
                     else f"services of type {SOLVE_POSTURE_TYPE}")
            return f"no posture service ({where}) available after {self.discovery_timeout_s:g} s"
        reasons = []
        for service in names:
            generator = self._generators.get(service)
            if service in excluded:
                reasons.append(f"{service} {excluded[service]}")
            elif generator is not None and generator.suspect:
                reasons.append(f"{service} {generator.suspect}")
            elif service not in ready:
                reasons.append(f"{service} is not reachable")
        return (f"no posture service usable for {self.discovery_timeout_s:g} s: "
                + "; ".join(reasons))

    # ------------------------------------------------------------------ health
    def _check_health(self, now, notify, names, calls, starving_since=None) -> None:
        """Send and collect health requests: to suspect generators, and to generators with a
        call (of this batch, or abandoned) running for more than health_interval_s; every
        health_interval_s, and to a suspect at once when the batch has had nowhere else to go
        since `starving_since`."""
        with self._lock:
            watched = {c.service for c in list(calls) + self._stale
                       if now - c.sent >= self.health_interval_s}
            watched |= {s for s, g in self._generators.items() if g.suspect}
            for service in sorted(watched & set(names)):
                generator = self._generator(service)
                if generator.ping is not None:
                    self._collect_ping(service, generator, now)
                due = now - generator.last_ping >= self.health_interval_s or (
                    starving_since is not None and generator.suspect
                    and generator.last_ping < starving_since)
                if generator.ping is None and due:
                    client = generator.health_client
                    if not client.service_is_ready():
                        # no health service to clear a suspicion: a quarantine instead
                        if generator.suspect and generator.suspect_until == float("inf"):
                            generator.suspect_until = now + self.quarantine_s
                        continue
                    generator.ping = client.call_async(GeneratorHealth.Request())
                    generator.ping.add_done_callback(notify)
                    generator.ping_sent = generator.last_ping = now

    def _collect_ping(self, service, generator, now):
        future = generator.ping
        if future.done():
            generator.ping = None
            try:
                status = future.result()
            except Exception:  # transport failure: as if unanswered
                return
            generator.held = (generator.ping_sent, frozenset([status.solving, *status.queued]))
            self._clear_suspect(service, "answers its health check again")
        elif now - generator.ping_sent > self.health_timeout_s:
            generator.ping = None
            try:
                generator.health_client.remove_pending_request(future)
            except Exception:
                pass
            if not generator.suspect:
                self._suspect(service, f"did not answer its health check within "
                              f"{self.health_timeout_s:g} s", now)

    def _lost(self, call: _Call) -> bool:
        """True once two health answers in a row, asked after the call had time to arrive, did
        not list its request."""
        if not call.request_id:
            return False
        with self._lock:
            asked, held = self._generators[call.service].held
        if asked <= call.checked or asked - call.sent < _LOST_GRACE_S:
            return False
        call.checked = asked
        call.misses = 0 if call.request_id in held else call.misses + 1
        return call.misses >= 2

    def _suspect(self, service, why, now):
        with self._lock:
            generator = self._generator(service)
            generator.suspect, generator.suspect_until = why, float("inf")
        self.node.get_logger().warning(
            f"posture service {service} {why}: no requests are sent to it until it answers "
            f"{health_service_name(service)}")

    def _clear_suspect(self, service, why):
        with self._lock:
            generator = self._generators[service]
            if not generator.suspect:
                return
            generator.suspect, generator.suspect_until = "", float("inf")
        self.node.get_logger().info(f"posture service {service} {why}: it is used again")

    def _answered(self, service):
        """An answer proves the generator alive."""
        self._clear_suspect(service, "answered")

    def _busy(self, service, now):
        with self._lock:
            generator = self._generators[service]
            generator.busy_until = now + generator.busy_backoff
            generator.busy_backoff = min(2 * generator.busy_backoff, _BUSY_BACKOFF_S[1])

    def _not_busy(self, service):
        with self._lock:
            self._generators[service].busy_backoff = _BUSY_BACKOFF_S[0]

    # ------------------------------------------------------------------ calls
    def _release(self, service):
        with self._lock:
            self._load[service] = max(0, self._load.get(service, 0) - 1)

    def _drop(self, call: _Call):
        """Forget a call: its reply, if it ever comes, is ignored; its load is released."""
        try:
            self._client(call.service).remove_pending_request(call.future)
        except Exception:
            pass
        self._release(call.service)

    def _abandon(self, call: _Call):
        """Leave a call running: its reply is ignored, its load counted until it answers."""
        with self._lock:
            self._stale.append(call)
            self.abandoned += 1

    def _reap_stale(self, now):
        """Abandoned calls: release the load of those answered, or no longer held by their
        generator; those past their call timeout are dropped, and make their service suspect
        unless it has answered a health request since."""
        with self._lock:
            stale, self._stale = self._stale, []
        keep = []
        for call in stale:
            if call.future.done():
                self._release(call.service)
                self._answered(call.service)
            elif now > call.deadline:
                self._drop(call)
                if self._generators[call.service].held[0] < call.sent:  # no sign of life since
                    self._suspect(call.service, f"timed out after {self.call_timeout_s:g} s "
                                  "(an abandoned call)", now)
            elif self._lost(call):
                self._drop(call)
            else:
                keep.append(call)
        with self._lock:
            self._stale.extend(keep)

    def _send(self, service, payload, request_id, notify) -> _Call:
        request = SolvePosture.Request()
        request.problem_json = payload
        client = self._client(service)
        with self._lock:
            future = client.call_async(request)
            self.calls += 1
        future.add_done_callback(notify)
        now = time.monotonic()
        return _Call(service, future, now, now + self.call_timeout_s, request_id)

    def destroy(self):
        with self._lock:
            clients = list(self._clients.values())
            clients += [g.health_client for g in self._generators.values()]
            for client in clients:
                try:
                    self.node.destroy_client(client)
                except Exception:
                    pass
            self._clients.clear()
            self._generators.clear()


def _result_of(request: dict, response) -> dict:
    if not response.success:
        return solver_error_result(request, response.error_code,
                                   f"{response.error_code}: {response.message}")
    try:
        result = json.loads(response.result_json)
    except ValueError as exc:
        return solver_error_result(request, "INVALID_RESULT", f"result_json is not JSON: {exc}")
    if not isinstance(result, dict):
        return solver_error_result(request, "INVALID_RESULT", "result_json is not an object")
    return result
