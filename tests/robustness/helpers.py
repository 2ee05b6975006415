"""Helpers of the robustness tests (fixtures are in conftest.py)."""
from __future__ import annotations

import json
import threading
import time
from pathlib import Path

from tests.support.ros_harness import REPO

PLAN_TIMEOUT = 300.0  # safety net of a PlanContacts call; every request has a smaller budget

ERROR_CODES = {
    "INVALID_JSON", "SCHEMA_VIOLATION", "NOT_FINITE", "UNKNOWN_SCENARIO", "UNKNOWN_ENTITY",
    "UNKNOWN_SURFACE", "UNKNOWN_CONTACT", "UNKNOWN_JOINT", "UNKNOWN_LINK", "SURFACE_REUSED",
    "INVALID_MODEL", "PATH_NOT_ALLOWED", "INVALID_SCENARIO", "REQUEST_TOO_LARGE",
    "PROBLEM_TOO_LARGE", "CONTRADICTORY_POSTURE", "INTERNAL_ERROR",
}
PLANNER_CODES = ERROR_CODES | {"BUSY", "REQUEST_ID_IN_USE"}


def rss_mb(pid: int) -> float:
    """Resident memory of a process (VmRSS, MB)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    raise RuntimeError(f"no VmRSS for pid {pid}")


def scenario_dict(name: str) -> dict:
    import yaml
    return yaml.safe_load((REPO / "config" / "scenarios" / f"{name}.yaml")
                          .read_text(encoding="utf-8"))


class PlanCall:
    """A PlanContacts call in a background thread; `.wait()` returns (response, plan)."""

    def __init__(self, client, service, request: dict, timeout=PLAN_TIMEOUT):
        from contact_planning_interfaces.srv import PlanContacts
        self.request = request
        self.response = None
        self.error = None
        self.answered_at = None
        self._done = threading.Event()
        msg = PlanContacts.Request()
        msg.request_json = json.dumps(request)

        def call():
            try:
                self.response = client.call(PlanContacts, service, msg, timeout=timeout)
            except BaseException as exc:  # reported by wait()
                self.error = exc
            self.answered_at = time.monotonic()
            self._done.set()

        self.thread = threading.Thread(target=call, daemon=True)
        self.thread.start()

    def done(self) -> bool:
        return self._done.is_set()

    def wait(self, timeout=PLAN_TIMEOUT):
        if not self._done.wait(timeout):
            raise TimeoutError(f"no PlanContacts response within {timeout} s")
        if self.error is not None:
            raise self.error
        plan = json.loads(self.response.plan_json) if self.response.plan_json else None
        return self.response, plan


def plan(client, service, request: dict, timeout=PLAN_TIMEOUT):
    """(response, plan dict or None) of one PlanContacts call."""
    return PlanCall(client, service, request, timeout).wait(timeout + 5)


def solve(client, service, problem, timeout=120.0):
    """The SolvePosture response to `problem` (a dict, or raw text)."""
    from contact_planning_interfaces.srv import SolvePosture
    msg = SolvePosture.Request()
    msg.problem_json = problem if isinstance(problem, str) else json.dumps(problem)
    return client.call(SolvePosture, service, msg, timeout=timeout)


def cancel(client, service, request_id=""):
    from contact_planning_interfaces.srv import CancelPlan
    msg = CancelPlan.Request()
    msg.request_id = request_id
    return client.call(CancelPlan, service, msg, timeout=30)


def events_of(messages, request_id):
    return [m for m in messages if m.get("request_id") == request_id]


def finished(request_id):
    return lambda ms: any(m.get("request_id") == request_id and m.get("kind") == "finished"
                          for m in ms)


def call_until_answered(client, srv_type, name, request, attempts=15, timeout=2.0):
    """Call a service until it answers. After a node is restarted, a client may still be matched
    with the dead process only (DDS notices the death after its lease): a request sent then is
    lost. Use with harmless requests (a refused one, a CancelPlan) to wait for the new server."""
    for _ in range(attempts - 1):
        try:
            return client.call(srv_type, name, request, timeout=timeout)
        except TimeoutError:
            continue
    return client.call(srv_type, name, request, timeout=timeout)
