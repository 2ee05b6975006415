"""PostureSolver over ROS: every posture request goes to a SolvePosture service.

The services are the ones given (``services``) or, when none is given, every service of type
``contact_planning_interfaces/srv/SolvePosture`` on the graph (looked up again at each batch, so
a generator started later joins in). The requests of one batch are spread over the services and
run concurrently: each service gets at most ``max_in_flight_per_service`` requests at a time
(a posture generator solves one request at a time; queueing more at one service would only make
their timeouts meaningless), the least loaded service first, ties in turn.

Failures: a call that times out (``call_timeout_s`` from the moment it is sent) or fails is
given to another service, and the failed service is left out for the rest of the batch; when no
service remains (or none appeared within ``discovery_timeout_s``) the batch raises
SolverUnavailable and the plan ends with status solver_error. A response with success=false
(the service refused the request) is the child's result ``{"status": "solver_error", ...}``: the
child is infeasible and the search goes on.

``solve_many`` blocks its caller; it must run in an executor thread other than the ones that
complete the client futures (a MultiThreadedExecutor and a reentrant callback group).
"""
from __future__ import annotations

import itertools
import json
import threading
import time
from collections import deque

from contact_planning_interfaces.srv import SolvePosture

from .core.solver_interface import SolverUnavailable

SOLVE_POSTURE_TYPE = "contact_planning_interfaces/srv/SolvePosture"
_POLL_S = 0.05


def solver_error_result(request: dict, code: str, message: str) -> dict:
    return {"status": "solver_error", "request_id": str(request.get("request_id", "")),
            "error_code": code, "message": message}


class ServicePostureSolver:
    def __init__(self, node, services=(), call_timeout_s=60.0, discovery_timeout_s=10.0,
                 callback_group=None, max_in_flight_per_service=1, stop_event=None):
        self.node = node
        self.services = [s for s in services if s]
        self.call_timeout_s = float(call_timeout_s)
        self.discovery_timeout_s = float(discovery_timeout_s)
        self.callback_group = callback_group
        self.max_in_flight = max(1, int(max_in_flight_per_service))
        self.stop_event = stop_event or threading.Event()
        self._clients: dict = {}
        self._load: dict = {}  # service name -> requests in flight (all batches)
        self._turn = itertools.count()
        self._last_used: dict = {}
        self._lock = threading.Lock()
        self.calls = 0
        self.failures = 0

    # ------------------------------------------------------------------ discovery
    def service_names(self) -> list:
        """The configured services, or the SolvePosture services on the graph (sorted)."""
        if self.services:
            return list(self.services)
        return sorted(name for name, types in self.node.get_service_names_and_types()
                      if SOLVE_POSTURE_TYPE in types)

    def _client(self, name):
        client = self._clients.get(name)
        if client is None:
            client = self.node.create_client(SolvePosture, name,
                                             callback_group=self.callback_group)
            self._clients[name] = client
            self._load.setdefault(name, 0)
        return client

    def ready_services(self, names=None) -> list:
        names = self.service_names() if names is None else names
        with self._lock:
            return [name for name in names if self._client(name).service_is_ready()]

    # ------------------------------------------------------------------ PostureSolver
    def solve_many(self, requests: list) -> list:
        requests = list(requests)
        results = [None] * len(requests)
        if not requests:
            return results
        payloads = [json.dumps(r, allow_nan=False) for r in requests]
        pending = deque(range(len(requests)))
        in_flight = {}  # index -> (service, future, deadline)
        excluded = {}  # service -> why it was left out of this batch
        done = threading.Condition()
        started = time.monotonic()

        def notify(_future):
            with done:
                done.notify_all()

        try:
            while pending or in_flight:
                if self.stop_event.is_set():
                    raise SolverUnavailable("the planner is shutting down")
                names = self.service_names()
                ready = [s for s in self.ready_services(names) if s not in excluded]
                if pending and not ready and not in_flight:
                    if excluded:
                        raise SolverUnavailable(
                            "no posture service left: " + "; ".join(
                                f"{s} {why}" for s, why in sorted(excluded.items())))
                    if time.monotonic() - started > self.discovery_timeout_s:
                        where = (", ".join(self.services) if self.services
                                 else f"services of type {SOLVE_POSTURE_TYPE}")
                        raise SolverUnavailable(f"no posture service ({where}) available after "
                                                f"{self.discovery_timeout_s:g} s")
                while pending:
                    service = self._pick(ready)
                    if service is None:
                        break
                    index = pending.popleft()
                    in_flight[index] = self._send(service, payloads[index], notify)
                with done:
                    if not self._any_done(in_flight):
                        done.wait(_POLL_S)
                now = time.monotonic()
                for index, (service, future, deadline) in list(in_flight.items()):
                    if future.done():
                        del in_flight[index]
                        self._release(service)
                        try:
                            response = future.result()
                        except Exception as exc:  # transport failure
                            self.failures += 1
                            excluded[service] = f"failed: {type(exc).__name__}: {exc}"
                            pending.appendleft(index)
                            continue
                        results[index] = _result_of(requests[index], response)
                    elif now > deadline:
                        del in_flight[index]
                        self._client(service).remove_pending_request(future)
                        self._release(service)
                        self.failures += 1
                        excluded[service] = f"timed out after {self.call_timeout_s:g} s"
                        pending.appendleft(index)
                    elif service not in names:
                        # the service left the graph while our call was in flight
                        del in_flight[index]
                        self._client(service).remove_pending_request(future)
                        self._release(service)
                        self.failures += 1
                        excluded[service] = "disappeared from the graph"
                        pending.appendleft(index)
        finally:
            for index, (service, future, _) in in_flight.items():
                self._client(service).remove_pending_request(future)
                self._release(service)
        return results

    # ------------------------------------------------------------------ internals
    def _pick(self, ready):
        """The least loaded ready service with room, ties to the one used longest ago."""
        with self._lock:
            candidates = [s for s in ready if self._load.get(s, 0) < self.max_in_flight]
            if not candidates:
                return None
            service = min(candidates, key=lambda s: (self._load.get(s, 0),
                                                     self._last_used.get(s, -1)))
            self._load[service] = self._load.get(service, 0) + 1
            self._last_used[service] = next(self._turn)
            return service

    def _release(self, service):
        with self._lock:
            self._load[service] = max(0, self._load.get(service, 0) - 1)

    def _send(self, service, payload, notify):
        request = SolvePosture.Request()
        request.problem_json = payload
        with self._lock:
            future = self._client(service).call_async(request)
        self.calls += 1
        future.add_done_callback(notify)
        return service, future, time.monotonic() + self.call_timeout_s

    @staticmethod
    def _any_done(in_flight) -> bool:
        return any(f.done() for _, f, _ in in_flight.values())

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
