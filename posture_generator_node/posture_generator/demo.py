"""The demo (scripts/demo.sh): both nodes in their own processes, one plan, shown as it runs.

    python -m posture_generator.demo [--scenario seed_s2_two_platforms] [--strategy greedy]
                                     [--generators 2] [--time-limit 300]

Starts the posture generator(s) and the contact planner as separate processes (python -m ...,
with the parameter files of config/params/), on a DDS domain of their own (ROS_DOMAIN_ID unless
it is already set) limited to this machine, waits for their services, asks the planner for a
plan, prints every planner event as it arrives (/contact_planner/events), then the plan as a
table and the search statistics, and stops the nodes (SIGINT, then SIGTERM, then SIGKILL).
Exit status: 0 when the goal was reached, 1 otherwise (2 when the nodes did not come up).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from .service_core import project_root

PLAN_SERVICE = "/contact_planner/plan_contacts"
EVENTS_TOPIC = "/contact_planner/events"


# --------------------------------------------------------------------------------------------
# Processes
# --------------------------------------------------------------------------------------------
class Child:
    def __init__(self, name, module, params, log_dir, env, extra_args=()):
        self.name = name
        self.log_path = Path(log_dir) / f"{name}.log"
        self._log = open(self.log_path, "wb")
        command = [sys.executable, "-m", module, "--ros-args", "--params-file", str(params),
                   *extra_args]
        self.proc = subprocess.Popen(command, env=env, cwd=str(project_root()),
                                     stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)

    def alive(self):
        return self.proc.poll() is None

    def tail(self, lines=20):
        try:
            text = self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""
        return "\n".join(text.splitlines()[-lines:])

    def stop(self):
        for sig, grace in ((signal.SIGINT, 10.0), (signal.SIGTERM, 5.0), (signal.SIGKILL, 5.0)):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=grace)
            except subprocess.TimeoutExpired:
                continue
        self._log.close()
        return self.proc.returncode


def _params_for(name, section, base, out_dir):
    """A params file keyed by a renamed node's name (the YAML of `base`, section renamed)."""
    import yaml
    data = yaml.safe_load(Path(base).read_text(encoding="utf-8"))
    path = Path(out_dir) / f"{name}.params.yaml"
    path.write_text(yaml.safe_dump({name: data[section]}), encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# Printing
# --------------------------------------------------------------------------------------------
def fmt_posture(contacts) -> str:
    return "{" + ",".join(contacts or []) + "}"


def fmt_event(event) -> str | None:
    kind = event.get("kind")
    t = f"[{event.get('time_s', 0.0):6.2f} s]"
    if kind == "started":
        return (f"{t} planning with {event['strategy']}: {fmt_posture(event['initial_posture'])}"
                f" -> {fmt_posture(event['final_posture'])}")
    if kind == "child_solved":
        change = ""
        if event.get("transition"):
            sign = "+" if event["transition"] == "transfer" else "-"
            change = f" {event['transition']} ({sign}{event['changed_contact']})"
        status = event["status"] + (" (retry)" if event.get("retry") else "")
        metric = (f" metric {event['metric']:.4g}" if event.get("metric") is not None else "")
        # a refused posture's sentence, or why its motion was not found
        reason = f" {event.get('message') or event.get('reason')}" \
            if event.get("message") or event.get("reason") else ""
        return (f"{t}   {status:<11} {fmt_posture(event['contacts']):<10}{change}{metric} "
                f"({event['solve_time_s']:.2f} s){reason}")
    if kind == "motion_planned":
        reason = f" {event['reason']}" if event.get("reason") else ""
        return (f"{t}   motion {event['status']:<9} {fmt_posture(event['parent'])} -> "
                f"{fmt_posture(event['contacts'])} ({event['compute_time_s']:.2f} s){reason}")
    if kind == "node_expanded":
        return (f"{t} expand {fmt_posture(event['contacts'])} (depth {event['depth']}, "
                f"cost so far {event['cumulative_cost']:.4g}, {event['n_children']} children)")
    if kind == "backtrack":
        return f"{t} backtrack {fmt_posture(event['from'])} -> {fmt_posture(event['to'])}"
    if kind == "goal_reached":
        return (f"{t} goal reached at {fmt_posture(event['contacts'])}, cumulative cost "
                f"{event['cumulative_cost']:.4g}")
    if kind == "budget_exhausted":
        return f"{t} budget exhausted ({event['which']})"
    if kind == "initial_infeasible":
        return f"{t} the initial posture is infeasible ({event['status']})"
    if kind == "solver_error":
        return f"{t} posture solver error: {event['message']}"
    if kind == "finished":
        return f"{t} finished: {event['status']}"
    return f"{t} {kind}"


def _object_name(plan):
    for posture in plan.get("postures", []):
        goal = posture["result"].get("goal")
        if goal:
            return goal["object"]
        for name, entity in posture["result"]["entities"].items():
            if entity["kind"] in ("object", "floating_robot"):
                return name
    return None


def plan_table(plan) -> str:
    obj = _object_name(plan)
    header = f"{'#':>2}  {'contacts':<10} {'transition':<16} {'metric':>10} {'cumulative':>11}"
    header += f"  {obj + ' position (m)' if obj else '':<26}  motion from the previous posture"
    lines = [header, "-" * len(header)]
    for index, posture in enumerate(plan["postures"], start=1):
        transition = "start"
        if posture["transition"]:
            sign = "+" if posture["transition"] == "transfer" else "-"
            transition = f"{posture['transition']} {sign}{posture['changed_contact']}"
        where = ""
        if obj:
            x, y, z = posture["result"]["entities"][obj]["base"]["position"]
            where = f"({x:6.3f}, {y:6.3f}, {z:6.3f})"
        lines.append(f"{index:>2}  {fmt_posture(posture['contacts']):<10} {transition:<16} "
                     f"{posture['metric']:>10.4g} {posture['cumulative_cost']:>11.4g}  "
                     f"{where:<26}  {_motion_text(posture)}".rstrip())
    return "\n".join(lines)


def _motion_text(posture) -> str:
    motion = (posture.get("result") or {}).get("motion")
    if not isinstance(motion, dict):
        return ""
    if motion.get("status") != "found":
        return "not found"
    checks = motion.get("checks") or {}
    return (f"{motion['method']}, {motion['duration_s']:.1f} s, {len(motion['waypoints'])} "
            f"waypoints, >= {1e3 * (checks.get('min_distance') or 0):.0f} mm clear "
            f"(computed in {motion['compute_time_s']:.2f} s)")


def statistics_text(plan) -> str:
    s = plan["statistics"]
    rate = s["postures_solved"] / s["wall_time_s"] if s["wall_time_s"] > 0 else float("nan")
    refused = ", ".join(f"{n} {status}" for status, n in s["refused"].items() if n)
    retried = (f", {s['retried']} retried ({s['retried_solved']} then solved)"
               if s["retried"] else "")
    return (f"{s['nodes_expanded']} nodes expanded, {s['postures_solved']} postures solved "
            f"({s['feasible']} feasible, {s['infeasible']} refused{': ' + refused if refused else ''}"
            f"{retried}, {rate:.1f}/s), {s['backtracks']} backtracks, "
            f"peak {s['peak_stored_nodes']} stored nodes, "
            f"{s.get('motions_not_found', 0)} children refused for want of a motion, "
            f"{s['wall_time_s']:.2f} s")


# --------------------------------------------------------------------------------------------
# Main
# --------------------------------------------------------------------------------------------
def parse_args(argv):
    parser = argparse.ArgumentParser(prog="python -m posture_generator.demo",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--scenario", default="seed_s2_two_platforms")
    parser.add_argument("--strategy", choices=("greedy", "optimal"), default="greedy")
    # two: a child's motion is then planned while the other generator solves the next
    # postures (run.py, SearchRun.enter_expanding)
    parser.add_argument("--generators", type=int, default=2,
                        help="posture generator processes (default 2)")
    parser.add_argument("--time-limit", type=float, default=300.0,
                        help="planning budget in seconds (default 300)")
    parser.add_argument("--startup-timeout", type=float, default=60.0)
    return parser.parse_args(argv)


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    root = project_root()
    params_dir = root / "config" / "params"
    env = dict(os.environ)
    env.setdefault("ROS_DOMAIN_ID", str(1 + os.getpid() % 100))
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("CONTACT_PLANNING_ROOT", str(root))
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    log_dir = Path(tempfile.mkdtemp(prefix="contact_planning_demo_"))
    env.setdefault("ROS_LOG_DIR", str(log_dir / "ros"))
    print(f"demo: scenario {args.scenario}, strategy {args.strategy}, "
          f"ROS_DOMAIN_ID {env['ROS_DOMAIN_ID']}, node logs in {log_dir}", flush=True)

    import rclpy
    from rclpy.executors import MultiThreadedExecutor
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.signals import SignalHandlerOptions
    from std_msgs.msg import String

    from contact_planning_interfaces.srv import PlanContacts, SolvePosture

    children = []
    rclpy.init(domain_id=int(env["ROS_DOMAIN_ID"]),
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("contact_planning_demo")
    executor = MultiThreadedExecutor(num_threads=2)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    code = 1
    try:
        generator_names = ["posture_generator"] + [f"posture_generator_{i}"
                                                   for i in range(2, args.generators + 1)]
        for name in generator_names:
            params = params_dir / "posture_generator.yaml"
            extra = []
            if name != "posture_generator":
                params = _params_for(name, "posture_generator", params, log_dir)
                extra = ["-r", f"__node:={name}"]
            children.append(Child(name, "posture_generator.posture_generator_node", params,
                                  log_dir, env, extra))
        children.append(Child("contact_planner", "contact_planner.contact_planner_node",
                              params_dir / "contact_planner.yaml", log_dir, env))

        # events: printed live, in order, as they arrive
        finished = threading.Event()
        rid = f"demo-{os.getpid()}"

        def on_event(msg):
            try:
                event = json.loads(msg.data)
            except ValueError:
                return
            if event.get("request_id") != rid:
                return
            line = fmt_event(event)
            if line:
                print(line, flush=True)
            if event.get("kind") == "finished":
                finished.set()

        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE)
        subscription = node.create_subscription(String, EVENTS_TOPIC, on_event, qos)

        # wait for the services (and the events topic), never longer than the startup timeout
        deadline = time.monotonic() + args.startup_timeout
        wanted = [(SolvePosture, f"/{n}/solve_posture") for n in generator_names]
        wanted.append((PlanContacts, PLAN_SERVICE))
        clients = {}
        for srv_type, name in wanted:
            clients[name] = client = node.create_client(srv_type, name)
            while not client.wait_for_service(timeout_sec=0.25):
                dead = [c for c in children if not c.alive()]
                if dead or time.monotonic() > deadline:
                    for c in dead or children:
                        print(f"--- {c.name} ({'exited ' + str(c.proc.returncode) if not c.alive() else 'running'}):\n{c.tail()}",
                              file=sys.stderr)
                    print(f"demo: {name} did not come up", file=sys.stderr)
                    return 2
        while subscription.get_publisher_count() < 1 and time.monotonic() < deadline:
            time.sleep(0.02)
        print(f"demo: {len(generator_names)} posture generator(s) and the planner are up", flush=True)

        request = PlanContacts.Request()
        request.request_json = json.dumps({"scenario": args.scenario, "strategy": args.strategy,
                                           "budgets": {"time_limit_s": args.time_limit},
                                           "request_id": rid})
        answered = threading.Event()
        future = clients[PLAN_SERVICE].call_async(request)
        future.add_done_callback(lambda _f: answered.set())
        if not answered.wait(args.time_limit + 120.0):
            print("demo: the planner did not answer", file=sys.stderr)
            return 1
        response = future.result()
        if not response.success:
            print(f"demo: plan request refused: {response.error_code}: {response.message}",
                  file=sys.stderr)
            return 1
        finished.wait(10.0)  # the last events may trail the response
        plan = json.loads(response.plan_json)
        print()
        print(f"plan {plan['status']} ({plan['strategy']}, {plan['scenario']}): {plan['message']}")
        if plan["postures"]:
            print(plan_table(plan))
        print(f"statistics: {statistics_text(plan)}")
        if (plan.get("recording") or {}).get("path"):
            print(f"recording: {plan['recording']['path']}")
        if plan["postures"]:
            from contact_planner.render import write_storyboard
            storyboard = root / "recordings" / f"{rid}_storyboard.png"
            write_storyboard(plan, storyboard, [root / "config"])
            print(f"storyboard: {storyboard}")
        code = 0 if plan["status"] == "goal_reached" else 1
        return code
    except KeyboardInterrupt:
        print("demo: interrupted", file=sys.stderr)
        return 130
    finally:
        for child in reversed(children):
            returncode = child.stop()
            if returncode not in (0, None):
                print(f"demo: {child.name} exited with {returncode} (log {child.log_path})",
                      file=sys.stderr)
        executor.shutdown(timeout_sec=2.0)
        # The spinning thread must have left rclpy before the interpreter exits: a daemon thread
        # still in the executor's wait when Python finalizes aborted the process ("terminate
        # called without an active exception", exit -6) in 2 of 12 runs (rclpy#1484).
        spinner.join(timeout=10.0)
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
