"""PostureSolver over ROS: every posture request goes to a SolvePosture service.

Discovery: the services given (``services``) or, when none is given, every service of type
``contact_planning_interfaces/srv/SolvePosture`` on the graph, looked up again while a batch
runs (at most every ``_NAMES_REFRESH_S``), so a generator started later joins in at once and
one that leaves the graph is dropped.

Dispatch: the requests of one batch (the children of one expansion) are spread over the ready
services and run concurrently: each service gets at most ``max_in_flight_per_service`` requests
at a time, counted over every plan the node runs (a posture generator solves one request at a
time; queueing more at one service would only make the call timeouts meaningless), the least
loaded service first, ties to the one used longest ago.

Faults:

* A call that times out (``call_timeout_s`` from the moment it was sent), fails in transport, or
  whose service leaves the graph, is re-sent to another service, and that service is left out
  for the rest of the batch. A service that timed out is also *quarantined* for
  ``quarantine_s``: later batches use it only when no other service is ready (a frozen
  generator then costs one timeout, not one per batch); an answer from it lifts the quarantine.
  When no service remains (or none appeared within ``discovery_timeout_s``), the batch raises
  SolverUnavailable naming each service and why: the plan ends with status solver_error.
* A response with success=false (the service refused the request) is the child's result
  ``{"status": "solver_error", "error_code", "message"}``: the child is infeasible, the search
  goes on; the refusal is kept (``PlanSolver.refusals``) so that the plan can say why.

Cancellation: ``solve_many(requests, cancelled)`` polls ``cancelled()`` every ``_POLL_S`` and
raises :class:`~contact_planner.core.solver_interface.Cancelled` at once: the plan answers
without waiting for the running solves. Their late replies are ignored, but each abandoned call
still counts against its service's load until it answers (or its call timeout passes, which
quarantines the service), so the next batches do not queue behind a generator that is still
busy with an abandoned solve.

``solve_many`` blocks its caller; it must not run in an executor thread the client futures need
(the node runs plans in threads of their own).
"""
from __future__ import annotations

import itertools
import json
import threading
import time
from collections import deque
from dataclasses import dataclass

from contact_planning_interfaces.srv import SolvePosture

from .core.solver_interface import Cancelled, SolverUnavailable

SOLVE_POSTURE_TYPE = "contact_planning_interfaces/srv/SolvePosture"
_POLL_S = 0.05
_NAMES_REFRESH_S = 0.25


def solver_error_result(request: dict, code: str, message: str) -> dict:
    return {"status": "solver_error", "request_id": str(request.get("request_id", "")),
            "error_code": code, "message": message}


@dataclass
class _Call:
    service: str
    future: object
    deadline: float


class PlanSolver:
    """The PostureSolver one plan uses: the node's shared solver with this plan's cancel flag.
    Remembers the first refusals (success=false responses) for the plan's message."""

    MAX_REFUSALS = 5

    def __init__(self, shared: "ServicePostureSolver", cancelled=None):
        self.shared = shared
        self.cancelled = cancelled
        self.refusals: list = []

    def solve_many(self, requests: list) -> list:
        results = self.shared.solve_many(requests, self.cancelled)
        for result in results:
            if isinstance(result, dict) and result.get("error_code") and \
                    len(self.refusals) < self.MAX_REFUSALS:
                self.refusals.append(result["message"])
        return results


class ServicePostureSolver:
    def __init__(self, node, services=(), call_timeout_s=60.0, discovery_timeout_s=10.0,
                 callback_group=None, max_in_flight_per_service=1, stop_event=None,
                 quarantine_s=30.0):
        self.node = node
        self.services = [s for s in services if s]
        self.call_timeout_s = float(call_timeout_s)
        self.discovery_timeout_s = float(discovery_timeout_s)
        self.quarantine_s = float(quarantine_s)
        self.callback_group = callback_group
        self.max_in_flight = max(1, int(max_in_flight_per_service))
        self.stop_event = stop_event or threading.Event()
        self._clients: dict = {}
        self._load: dict = {}  # service name -> requests in flight (all batches, all plans)
        self._quarantine: dict = {}  # service name -> (until, why)
        self._stale: list = []  # abandoned calls still counted in their service's load
        self._turn = itertools.count()
        self._last_used: dict = {}
        self._names = (-1e9, [])  # (when, names) of the last graph lookup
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
                client = self.node.create_client(SolvePosture, name,
                                                 callback_group=self.callback_group)
                self._clients[name] = client
                self._load.setdefault(name, 0)
            return client

    def ready_services(self, names=None) -> list:
        names = self.service_names() if names is None else names
        return [name for name in names if self._client(name).service_is_ready()]

    def load(self) -> dict:
        """Requests in flight per service (abandoned ones included)."""
        with self._lock:
            return dict(self._load)

    def quarantined(self) -> dict:
        now = time.monotonic()
        with self._lock:
            return {s: why for s, (until, why) in self._quarantine.items() if until > now}

    # ------------------------------------------------------------------ PostureSolver
    def solve_many(self, requests: list, cancelled=None) -> list:
        requests = list(requests)
        results = [None] * len(requests)
        if not requests:
            return results
        payloads = [json.dumps(r, allow_nan=False) for r in requests]
        pending = deque(range(len(requests)))
        in_flight: dict = {}  # index -> _Call
        excluded: dict = {}  # service -> why it was left out of this batch
        done = threading.Condition()
        started = time.monotonic()

        def notify(_future):
            with done:
                done.notify_all()

        try:
            while pending or in_flight:
                if (cancelled is not None and cancelled()) or self.stop_event.is_set():
                    raise Cancelled("the plan was cancelled" if not self.stop_event.is_set()
                                    else "the planner is shutting down")
                now = time.monotonic()
                self._reap_stale(now)
                names = self.service_names(_NAMES_REFRESH_S)
                ready = [s for s in self.ready_services(names) if s not in excluded]
                if pending and not ready and not in_flight:
                    if excluded:
                        raise SolverUnavailable(
                            "no posture service left: " + "; ".join(
                                f"{s} {why}" for s, why in sorted(excluded.items())))
                    if now - started > self.discovery_timeout_s:
                        where = (", ".join(self.services) if self.services
                                 else f"services of type {SOLVE_POSTURE_TYPE}")
                        raise SolverUnavailable(f"no posture service ({where}) available after "
                                                f"{self.discovery_timeout_s:g} s")
                while pending:
                    service = self._pick(ready, now)
                    if service is None:
                        break
                    index = pending.popleft()
                    in_flight[index] = self._send(service, payloads[index], notify)
                with done:
                    if not any(call.future.done() for call in in_flight.values()):
                        done.wait(_POLL_S)
                now = time.monotonic()
                for index, call in list(in_flight.items()):
                    service = call.service
                    if call.future.done():
                        del in_flight[index]
                        self._release(service)
                        try:
                            response = call.future.result()
                        except Exception as exc:  # transport failure
                            self.failures += 1
                            excluded[service] = f"failed: {type(exc).__name__}: {exc}"
                            self._retry_note(service, excluded[service], requests[index])
                            pending.appendleft(index)
                            continue
                        self._answered(service)
                        results[index] = _result_of(requests[index], response)
                    elif now > call.deadline:
                        del in_flight[index]
                        self._drop(call)
                        self.failures += 1
                        why = f"timed out after {self.call_timeout_s:g} s"
                        excluded[service] = why
                        self._quarantine_service(service, why, now)
                        self._retry_note(service, why, requests[index])
                        pending.appendleft(index)
                    elif service not in names:
                        # the service left the graph while our call was in flight
                        del in_flight[index]
                        self._drop(call)
                        self.failures += 1
                        excluded[service] = "disappeared from the graph"
                        self._retry_note(service, excluded[service], requests[index])
                        pending.appendleft(index)
        finally:
            # cancelled, shutting down or failed: the calls still running are abandoned; their
            # replies are ignored, their load is counted until they answer (see _reap_stale)
            if in_flight:
                with self._lock:
                    self._stale.extend(in_flight.values())
                    self.abandoned += len(in_flight)
        return results

    # ------------------------------------------------------------------ internals
    def _pick(self, ready, now):
        """The least loaded ready service with room, ties to the one used longest ago;
        quarantined services only when no other service is ready."""
        with self._lock:
            healthy = [s for s in ready if not self._is_quarantined(s, now)]
            pool = healthy or ready
            candidates = [s for s in pool if self._load.get(s, 0) < self.max_in_flight]
            if not candidates:
                return None
            service = min(candidates, key=lambda s: (self._load.get(s, 0),
                                                     self._last_used.get(s, -1)))
            self._load[service] = self._load.get(service, 0) + 1
            self._last_used[service] = next(self._turn)
            return service

    def _is_quarantined(self, service, now) -> bool:
        entry = self._quarantine.get(service)
        if entry is None:
            return False
        if entry[0] <= now:
            del self._quarantine[service]
            return False
        return True

    def _quarantine_service(self, service, why, now):
        with self._lock:
            self._quarantine[service] = (now + self.quarantine_s, why)
        self.node.get_logger().warning(
            f"posture service {service} {why}: quarantined for {self.quarantine_s:g} s "
            "(used only when no other service is ready)")

    def _answered(self, service):
        with self._lock:
            if self._quarantine.pop(service, None) is not None:
                self.node.get_logger().info(f"posture service {service} answers again")

    def _retry_note(self, service, why, request):
        self.node.get_logger().warning(
            f"posture request {request.get('request_id', '')}: {service} {why}; "
            "sending it to another service if one is left")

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

    def _reap_stale(self, now):
        """Abandoned calls: release the load of those answered; those past their call timeout
        are dropped and quarantine their service."""
        with self._lock:
            stale, self._stale = self._stale, []
        keep = []
        for call in stale:
            if call.future.done():
                self._release(call.service)
                self._answered(call.service)
            elif now > call.deadline:
                self._drop(call)
                self._quarantine_service(call.service,
                                         f"timed out after {self.call_timeout_s:g} s "
                                         "(an abandoned call)", now)
            else:
                keep.append(call)
        with self._lock:
            self._stale.extend(keep)

    def _send(self, service, payload, notify) -> _Call:
        request = SolvePosture.Request()
        request.problem_json = payload
        client = self._client(service)
        with self._lock:
            future = client.call_async(request)
            self.calls += 1
        future.add_done_callback(notify)
        return _Call(service, future, time.monotonic() + self.call_timeout_s)

    def destroy(self):
        with self._lock:
            for client in self._clients.values():
                try:
                    self.node.destroy_client(client)
                except Exception:
                    pass
            self._clients.clear()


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
