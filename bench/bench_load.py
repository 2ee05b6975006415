"""Load benchmark (issue 19): bursts of simultaneous requests, and how soon a plan's answer
follows the plan's end.

Starts one posture generator and the planner (recording on, into a temporary directory), each
in its own process, with their default parameter files, and talks to them with rclpy:

* bursts: for each N of ``--sizes`` (1..40), N SolvePosture calls (seed_s1_one_platform's
  {C1, C2} from the scenario's guess) sent at once, each from a client of its own, then N
  PlanContacts calls (seed_s1_one_platform, greedy) likewise. Per N: how many were answered
  with a result, answered BUSY, and lost (no answer within ``--solve-timeout`` /
  ``--plan-timeout``), and the percentiles of the time to the answer (all answers, and BUSY
  answers alone). Clients keep a history of ``--client-depth`` responses (default 100; see
  README, "Limits and faults": every client of a service receives the responses to all of
  them, so rclpy's default of 10 can drop a client's own answer in a burst); ``--client-depth
  10`` shows that.
* response delay: ``--plans`` plans (``--scenario``, default seed_s1_one_platform, with
  ``--generators`` generators, default 1) one after the other; for each, the
  time from the plan's end to the answer reaching the client, measured three ways: from the
  ``finished`` event's source time stamp (the search's end: includes drawing the plan's
  postures and finishing its bag), from the planner's log line of the plan's end (written
  just before it answers; the issue's measure), and from the ``/plan`` message's source time
  stamp (published just before the answer). The client spins a SingleThreadedExecutor, or a
  MultiThreadedExecutor (4 threads), or is the tests' RosClient (``harness``: a
  MultiThreadedExecutor too), in alternated blocks of 10 plans (``--executors``):
  rclpy 7.1 (Jazzy)'s MultiThreadedExecutor re-submits tasks that wait in its thread pool and
  can hold a ready response for up to seconds (ros2/rclpy#1452; fixed upstream by #1469 and
  #1547, not in Jazzy's release): the slow answers of issue 19.

    python bench/bench_load.py [--sizes 1,2,5,10,11,12,16,20,30,40] [--plans 150]
                               [--repo <other checkout>] [--name load]

``--repo`` runs the nodes of another checkout (same venv; e.g. the commit before issue 19) for
a before/after comparison. Writes bench/results/<name>.json.
"""
import argparse
import json
import os
import re
import sys
import tempfile
import threading
import time
from pathlib import Path

from common import ROOT, write
from tests.support.ros_harness import NodeProcess, node_env, params_file_for, test_domain_id

S1 = "seed_s1_one_platform"
GENERATOR, PLANNER = "pg_load", "cp_load"
SOLVE_SERVICE = f"/{GENERATOR}/solve_posture"
PLAN_SERVICE = f"/{PLANNER}/plan_contacts"
DELAY_SCENARIO = S1  # --scenario


def percentile(values, p):
    values = sorted(values)
    if not values:
        return None
    k = (len(values) - 1) * p
    lo, hi = int(k), min(int(k) + 1, len(values) - 1)
    return values[lo] + (values[hi] - values[lo]) * (k - lo)


def spread_ms(seconds) -> dict:
    if not seconds:
        return {"n": 0}
    ms = [1000.0 * s for s in seconds]
    return {"n": len(ms), "p50": percentile(ms, 0.5), "p90": percentile(ms, 0.9),
            "p99": percentile(ms, 0.99), "max": max(ms)}


# --------------------------------------------------------------------------------------------
# Nodes (of this checkout or of --repo)
# --------------------------------------------------------------------------------------------
def start_nodes(repo: Path, log_dir: Path, recording_dir: Path, generators=1):
    """The generators (the first one is GENERATOR, which the bursts use) and the planner."""
    env = node_env(log_dir, {"CONTACT_PLANNING_ROOT": str(repo)})
    paths = [str(repo / "posture_generator_node"), str(repo / "contact_planner_node")]
    env["PYTHONPATH"] = os.pathsep.join(paths + [env.get("PYTHONPATH", "")])
    params = repo / "config" / "params"
    names = [GENERATOR] + [f"{GENERATOR}_{i}" for i in range(2, generators + 1)]
    processes = [NodeProcess("posture_generator.posture_generator_node", name, [
        "--params-file", str(params_file_for(params / "posture_generator.yaml",
                                             "posture_generator", name, log_dir)),
        "-r", f"__node:={name}"], log_dir, env) for name in names]
    processes.append(NodeProcess("contact_planner.contact_planner_node", PLANNER, [
        "--params-file", str(params_file_for(
            params / "contact_planner.yaml", "contact_planner", PLANNER, log_dir,
            {"posture_services": [f"/{n}/solve_posture" for n in names],
             "recording_dir": str(recording_dir)})),
        "-r", f"__node:={PLANNER}"], log_dir, env))
    for process in processes:
        process.start()
    return processes


class Client:
    """An rclpy context, a node and an executor (single- or multi-threaded) in a thread."""

    def __init__(self, name, executor="single", depth=100):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import MultiThreadedExecutor, SingleThreadedExecutor
        from rclpy.qos import QoSProfile
        self.qos = QoSProfile(depth=depth)
        if executor == "harness":  # the tests' client (tests/support/ros_harness.py)
            from tests.support.ros_harness import RosClient
            self.harness = RosClient(name)
            self.context, self.node = self.harness.context, self.harness.node
            self.executor = self.harness.executor
            return
        self.harness = None
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        self.context = Context()
        rclpy.init(context=self.context, domain_id=test_domain_id())
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = (MultiThreadedExecutor(num_threads=4, context=self.context)
                         if executor == "multi" else SingleThreadedExecutor(context=self.context))
        self.executor.add_node(self.node)
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:
            pass

    def clients(self, srv_type, name, n):
        made = [self.node.create_client(srv_type, name, qos_profile=self.qos) for _ in range(n)]
        for client in made:
            if not client.wait_for_service(timeout_sec=60.0):
                raise TimeoutError(f"{name} not available")
        return made

    def close(self):
        import rclpy
        if self.harness is not None:
            self.harness.close()
            return
        self.executor.shutdown(timeout_sec=2.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


# --------------------------------------------------------------------------------------------
# Bursts
# --------------------------------------------------------------------------------------------
def burst(clients, make_request, timeout) -> dict:
    """Send one request from each client at once; outcome counts and answer times."""
    done = threading.Condition()
    answers = {}
    started = time.monotonic()
    futures = []
    for i, client in enumerate(clients):
        future = client.call_async(make_request(i))

        def answered(f, i=i):
            with done:
                answers[i] = (time.monotonic() - started, f.result())
                done.notify_all()
        future.add_done_callback(answered)
        futures.append(future)
    deadline = started + timeout
    with done:
        while len(answers) < len(clients) and time.monotonic() < deadline:
            done.wait(0.1)
    for client, future in zip(clients, futures):
        if not future.done():
            client.remove_pending_request(future)
    busy = [t for t, r in answers.values() if not r.success and r.error_code == "BUSY"]
    results = [t for t, r in answers.values() if r.success]
    other = sorted({r.error_code for _t, r in answers.values()
                    if not r.success and r.error_code != "BUSY"})
    return {"sent": len(clients), "answered": len(results), "busy": len(busy),
            "other_refusals": other, "lost": len(clients) - len(answers),
            "latency_ms": spread_ms([t for t, _r in answers.values()]),
            "busy_latency_ms": spread_ms(busy)}


def bursts(client, sizes, solve_timeout, plan_timeout) -> dict:
    from contact_planning_interfaces.srv import PlanContacts, SolvePosture
    solve_clients = client.clients(SolvePosture, SOLVE_SERVICE, max(sizes))
    plan_clients = client.clients(PlanContacts, PLAN_SERVICE, max(sizes))
    out = {"solve_posture": {}, "plan_contacts": {}}
    for n in sizes:
        def solve_request(i, n=n):
            return SolvePosture.Request(problem_json=json.dumps(
                {"scenario": S1, "contacts": ["C1", "C2"], "request_id": f"s{n}-{i}"}))

        def plan_request(i, n=n):
            return PlanContacts.Request(request_json=json.dumps(
                {"scenario": S1, "strategy": "greedy", "request_id": f"p{n}-{i}"}))
        out["solve_posture"][n] = burst(solve_clients[:n], solve_request, solve_timeout)
        out["plan_contacts"][n] = burst(plan_clients[:n], plan_request, plan_timeout)
        for service, figures in out.items():
            f = figures[n]
            print(f"  {service:13s} N={n:2d}: answered {f['answered']:2d}, BUSY {f['busy']:2d}, "
                  f"lost {f['lost']:2d}; latency p50 {f['latency_ms'].get('p50', 0):7.0f} ms, "
                  f"p99 {f['latency_ms'].get('p99', 0):7.0f} ms", flush=True)
        time.sleep(1.0)  # abandoned plans of a lossy build finish before the next burst
    return out


# --------------------------------------------------------------------------------------------
# Response delay after the plan's end
# --------------------------------------------------------------------------------------------
class Stamps:
    """Source and reception stamps of the planner's finished events and plans, by request."""

    def __init__(self, client, drawings=False):
        from std_msgs.msg import String
        from rclpy.qos import DurabilityPolicy, QoSProfile
        self.finished, self.plan = {}, {}
        self.take_lag, self.transit = [], []
        self._lock = threading.Lock()
        if drawings:  # a caller that also shows the plan, as RViz would: markers, joint states
            from sensor_msgs.msg import JointState
            from visualization_msgs.msg import MarkerArray
            for topic, kind in (("markers", MarkerArray), ("joint_states", JointState)):
                client.node.create_subscription(kind, f"/{PLANNER}/{topic}", lambda _m: None,
                                                QoSProfile(depth=100))
        client.node.create_subscription(String, f"/{PLANNER}/events", self._on_event,
                                        QoSProfile(depth=1000))
        client.node.create_subscription(String, f"/{PLANNER}/plan", self._on_plan, QoSProfile(
            depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))

    def _on_event(self, msg, info):
        event = json.loads(msg.data)
        if event.get("kind") == "finished":
            with self._lock:
                self.finished[event["request_id"]] = info["source_timestamp"] / 1e9
                self._stages(event["request_id"], info)

    def _on_plan(self, msg, info):
        plan = json.loads(msg.data)
        with self._lock:
            self.plan[plan["request_id"]] = info["source_timestamp"] / 1e9
            self._stages(plan["request_id"], info)

    def _stages(self, rid, info):
        """DDS transit (published -> received by this process) and the executor's lag
        (received -> taken by the callback), by request (the transient-local plan of an
        earlier request, delivered when the subscription matches, is not counted)."""
        self.transit.append((rid, (info["received_timestamp"] - info["source_timestamp"]) / 1e9))
        self.take_lag.append((rid, time.time() - info["received_timestamp"] / 1e9))


def response_delays(kinds, plans, planner, depth, drawings=False) -> dict:
    """Plans one after the other, in blocks of 10 per client kind, alternated; one client
    exists at a time (two in one process would share its interpreter lock)."""
    from contact_planning_interfaces.srv import PlanContacts
    rows, take_lag, transit = [], {kind: [] for kind in kinds}, {kind: [] for kind in kinds}
    for block in range((plans + 9) // 10):
        kind = kinds[block % len(kinds)]
        client = Client(f"bench_load_{kind}_{os.getpid()}_{block}", kind, depth)
        try:
            stamps = Stamps(client, drawings)
            (caller,) = client.clients(PlanContacts, PLAN_SERVICE, 1)
            time.sleep(1.0)  # the subscriptions matched
            asked = [f"delay-{i}" for i in range(block * 10, min(plans, block * 10 + 10))]
            for rid in asked:
                rows.append(one_plan(caller, stamps, kind, rid))
            take_lag[kind] += [t for rid, t in stamps.take_lag if rid in asked]
            transit[kind] += [t for rid, t in stamps.transit if rid in asked]
        finally:
            client.close()
    logged = planner_log_times(planner.log_path)
    out = {}
    for kind in kinds:
        mine = [r for r in rows if r["kind"] == kind and not r.get("lost")]
        out[kind] = {
            "plans": len(mine), "lost": sum(1 for r in rows if r["kind"] == kind and r.get("lost")),
            "from_finished_event_ms": spread_ms([r["t"] - r["finished"] for r in mine
                                                 if r["finished"]]),
            "from_planner_log_ms": spread_ms([r["t"] - logged[r["rid"]] for r in mine
                                              if r["rid"] in logged]),
            "from_plan_message_ms": spread_ms([r["t"] - r["plan"] for r in mine if r["plan"]]),
            "dds_transit_ms": spread_ms(transit[kind]),      # finished events and plans
            "executor_take_lag_ms": spread_ms(take_lag[kind]),
            "over_500_ms": sum(1 for r in mine if r["finished"] and r["t"] - r["finished"] > 0.5),
        }
    return out


def one_plan(caller, stamps, kind, rid) -> dict:
    from contact_planning_interfaces.srv import PlanContacts
    done = threading.Event()
    received = {}
    future = caller.call_async(PlanContacts.Request(request_json=json.dumps(
        {"scenario": DELAY_SCENARIO, "strategy": "greedy", "request_id": rid})))
    future.add_done_callback(lambda _f: (received.setdefault("t", time.time()), done.set()))
    if not done.wait(120.0):
        return {"kind": kind, "rid": rid, "lost": True}
    assert future.result().success, future.result().message
    deadline = time.monotonic() + 5.0  # the finished event went out before the answer
    while (rid not in stamps.finished or rid not in stamps.plan) and time.monotonic() < deadline:
        time.sleep(0.01)
    return {"kind": kind, "rid": rid, "t": received["t"], "finished": stamps.finished.get(rid),
            "plan": stamps.plan.get(rid)}


def planner_log_times(path) -> dict:
    """request_id -> wall time of the planner's log line of the plan's end."""
    times = {}
    pattern = re.compile(r"\[INFO\] \[(\d+\.\d+)\] \[[^\]]+\]: plan (\S+): [a-z_]+, \d+ postures")
    for line in Path(path).read_text(errors="replace").splitlines():
        match = pattern.search(line)
        if match:
            times[match.group(2)] = float(match.group(1))
    return times


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="1,2,5,10,11,12,16,20,30,40")
    parser.add_argument("--plans", type=int, default=150)
    parser.add_argument("--executors", default="single,multi")
    parser.add_argument("--client-depth", type=int, default=100)
    parser.add_argument("--solve-timeout", type=float, default=60.0)
    parser.add_argument("--plan-timeout", type=float, default=180.0)
    parser.add_argument("--repo", type=Path, default=ROOT)
    parser.add_argument("--scenario", default=S1, help="of the response-delay plans")
    parser.add_argument("--generators", type=int, default=1)
    parser.add_argument("--drawings", action="store_true",
                        help="the delay clients also subscribe to the markers and joint states")
    parser.add_argument("--name", default="load")
    args = parser.parse_args()
    global DELAY_SCENARIO
    DELAY_SCENARIO = args.scenario
    sizes = [int(n) for n in args.sizes.split(",") if n]
    log_dir = Path(tempfile.mkdtemp(prefix="bench_load_"))
    processes = start_nodes(args.repo.resolve(), log_dir, log_dir / "recordings",
                            args.generators)
    planner = processes[-1]
    kinds = args.executors.split(",")
    try:
        figures = {}
        if sizes:
            print("bursts", flush=True)
            client = Client(f"bench_load_bursts_{os.getpid()}", kinds[0], args.client_depth)
            try:
                figures["bursts"] = bursts(client, sizes, args.solve_timeout, args.plan_timeout)
            finally:
                client.close()
        if args.plans:
            print(f"response delay over {args.plans} plans", flush=True)
            figures["response_delay"] = response_delays(kinds, args.plans, planner,
                                                        args.client_depth, args.drawings)
            for kind, f in figures["response_delay"].items():
                print(f"  {kind:6s} client: from the finished event p50 "
                      f"{f['from_finished_event_ms'].get('p50', 0):.1f} ms, p99 "
                      f"{f['from_finished_event_ms'].get('p99', 0):.1f} ms; from the planner's "
                      f"log p99 {f['from_planner_log_ms'].get('p99', 0):.1f} ms; over 0.5 s: "
                      f"{f['over_500_ms']} of {f['plans']}", flush=True)
    finally:
        for process in reversed(processes):
            process.stop()
    from common import commit_of
    write(args.name, {"nodes_from": {"repo": str(args.repo), "commit": commit_of(args.repo)},
                      "client_depth": args.client_depth, "sizes": sizes,
                      "delay_scenario": args.scenario, "generators": args.generators,
                      "delay_clients_take_drawings": args.drawings, **figures,
                      "logs": str(log_dir)})


if __name__ == "__main__":
    sys.exit(main())
