"""Run the suite's nodes in their own processes and talk to them with rclpy, as a user's node would.

Isolation: every test session uses its own DDS domain (``test_domain_id()``), chosen at random
among the IDs whose DDS ports are safe, locked against other sessions of this suite and checked
empty by a short discovery before use (tests/support/ros_domain.py says how and which IDs);
$CONTACT_PLANNING_TEST_DOMAIN_ID, if set, is used instead, after the same lock and check (a
session refuses to start on a domain in use). A ROS_DOMAIN_ID inherited from the shell is not
reused, since it is often the one everybody on the machine shares. Discovery stays on this
machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST). ``private_domain_id(purpose)`` gives a test
a second checked domain of its own (e.g. for nodes that must not meet the session's).

Processes: ``python -m <module> --ros-args --params-file ...`` in a new session (its own process
group), stdout and stderr to a log file (its path is in every failure message). ``stop()`` sends
SIGINT to the group, then SIGTERM, then SIGKILL, each after a grace period, so that nothing a test
started survives it. Waiting is on conditions (the service on the graph, a message received),
never a blind sleep.

Fixtures (import them into a test module, or into a directory's conftest.py):
  ros_client         session: an rclpy context of its own and a client node spinning in a thread
  ros_log_dir        session: where node logs go
The node-process fixtures are module-scoped and live in the test modules (they differ per module).
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[2]
PARAMS_DIR = REPO / "config" / "params"
MODEL_DIRS = [str(REPO / "config")]
SOLVE_POSTURE_TYPE = "contact_planning_interfaces/srv/SolvePosture"


# --------------------------------------------------------------------------------------------
# Environment
# --------------------------------------------------------------------------------------------
_domains: dict = {}  # purpose -> the domain this session claimed for it


def test_domain_id() -> int:
    """The session's domain: claimed (locked and checked empty) on first use."""
    if "session" not in _domains:
        from tests.support import ros_domain
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        forced = os.environ.get("CONTACT_PLANNING_TEST_DOMAIN_ID", "").strip()
        try:
            _domains["session"] = (ros_domain.claim(int(forced)) if forced
                                   else ros_domain.choose())
        except ros_domain.DomainUnavailable as why:
            pytest.exit(f"no private ROS domain for the tests: {why}", returncode=3)
        # what any process a test starts inherits, node_env() or not
        os.environ["ROS_DOMAIN_ID"] = str(_domains["session"])
    return _domains["session"]


test_domain_id.__test__ = False  # not a test, despite its name


def private_domain_id(purpose: str) -> int:
    """Another checked domain of this session's, one per `purpose` (not the session's)."""
    if purpose not in _domains:
        from tests.support import ros_domain
        test_domain_id()
        _domains[purpose] = ros_domain.choose(exclude=_domains.values())
    return _domains[purpose]


def node_env(log_dir=None, extra=None) -> dict:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(test_domain_id())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    env.setdefault("CONTACT_PLANNING_ROOT", str(REPO))
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    env.update(extra or {})
    return env


def env_sh_environment(extra=None, log_dir=None) -> dict:
    """The environment of the README's shell: a bash with nothing but HOME, PATH and LANG,
    after `source env.sh`; then this session's isolation (its domain, LOCALHOST discovery) and
    `extra`. Nothing of the test process's own paths leaks in, so a program that works here
    works in a user's shell after `source env.sh`."""
    base = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/local/bin:/usr/bin:/bin",
            "LANG": os.environ.get("LANG", "C.UTF-8")}
    out = subprocess.run(["bash", "-c", 'source "$1" && env -0', "env.sh", str(REPO / "env.sh")],
                         env=base, cwd="/", capture_output=True, timeout=120)
    assert out.returncode == 0, f"source env.sh failed: {out.stderr.decode(errors='replace')}"
    env = dict(item.split("=", 1) for item in out.stdout.decode().split("\0") if "=" in item)
    for key in ("_", "SHLVL", "PWD", "OLDPWD"):
        env.pop(key, None)
    env.update({"ROS_DOMAIN_ID": str(test_domain_id()),
                "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
                "PYTHONUNBUFFERED": "1", "RCUTILS_COLORIZED_OUTPUT": "0"})
    if log_dir is not None:
        env["ROS_LOG_DIR"] = str(log_dir)
    env.update(extra or {})
    return env


def installed_executable_dir(package: str, env: dict) -> Path:
    """<prefix>/lib/<package> for the first prefix of env's AMENT_PREFIX_PATH whose ament index
    lists the package: where `ros2 run` looks (ros2pkg's get_executable_paths)."""
    for prefix in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        marker = Path(prefix) / "share" / "ament_index" / "resource_index" / "packages" / package
        if prefix and marker.is_file():
            return Path(prefix) / "lib" / package
    raise AssertionError(f"package {package} is not in the ament index of AMENT_PREFIX_PATH "
                         f"{env.get('AMENT_PREFIX_PATH')!r}")


def installed_executables(package: str, env: dict) -> list:
    """The names `ros2 pkg executables <package>` lists: executable files of lib/<package>."""
    directory = installed_executable_dir(package, env)
    return sorted(p.name for p in directory.iterdir() if p.is_file() and os.access(p, os.X_OK))


def installed_executable(package: str, executable: str, env: dict) -> Path:
    """The program `ros2 run <package> <executable>` starts (ros2run's get_executable_path)."""
    path = installed_executable_dir(package, env) / executable
    assert path.is_file() and os.access(path, os.X_OK), f"{package} has no executable {executable}"
    return path


def params_file_for(base: Path, section: str, node_name: str, out_dir: Path,
                    overrides: dict | None = None) -> Path:
    """A copy of params file `base` whose section `section` is keyed by `node_name` (a renamed
    node reads only its own name's section) with `overrides` applied."""
    data = yaml.safe_load(Path(base).read_text(encoding="utf-8"))
    params = dict(data[section]["ros__parameters"])
    params.update(overrides or {})
    path = Path(out_dir) / f"{node_name}.params.yaml"
    path.write_text(yaml.safe_dump({node_name: {"ros__parameters": params}}), encoding="utf-8")
    return path


# --------------------------------------------------------------------------------------------
# Node processes
# --------------------------------------------------------------------------------------------
class NodeProcess:
    """One node in its own process (and process group): `python -m <module> --ros-args
    <ros_args>`, or `command` as given (e.g. an installed console script, as `ros2 run` and
    `ros2 launch` start it)."""

    def __init__(self, module: str | None, name: str, ros_args=(), log_dir=None, env=None,
                 command=None):
        self.module = module
        self.name = name
        self.ros_args = list(ros_args)
        self.log_dir = Path(log_dir) if log_dir else Path.cwd()
        self.log_path = self.log_dir / f"{name}.log"
        self.env = env if env is not None else node_env(self.log_dir)
        self._command = [str(word) for word in command] if command else None
        self.proc: subprocess.Popen | None = None
        self.stop_signal: str | None = None  # the signal that ended it (SIGINT, SIGTERM, SIGKILL)
        self._log = None

    @property
    def command(self) -> list:
        if self._command:
            return list(self._command)
        return [sys.executable, "-m", self.module, "--ros-args", *self.ros_args]

    def start(self) -> "NodeProcess":
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self._log = open(self.log_path, "ab")
        self._log.write(f"$ {' '.join(self.command)}\n".encode())
        self._log.flush()
        self.proc = subprocess.Popen(self.command, cwd=str(REPO), env=self.env,
                                     stdin=subprocess.DEVNULL, stdout=self._log,
                                     stderr=subprocess.STDOUT, start_new_session=True)
        return self

    @property
    def pid(self) -> int:
        return self.proc.pid

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @property
    def returncode(self):
        return None if self.proc is None else self.proc.poll()

    def log_text(self) -> str:
        try:
            return self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""

    def log_tail(self, lines=40) -> str:
        return "\n".join(self.log_text().splitlines()[-lines:])

    def describe(self) -> str:
        return (f"{self.name} (pid {self.proc.pid if self.proc else '-'}, "
                f"returncode {self.returncode}, log {self.log_path}):\n{self.log_tail()}")

    def signal_group(self, sig) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass

    def stop(self, grace_int=10.0, grace_term=5.0, grace_kill=5.0):
        """SIGINT, then SIGTERM, then SIGKILL to the process group; returns the exit code."""
        if self.proc is None:
            return None
        if self.proc.poll() is None:
            for sig, grace in ((signal.SIGINT, grace_int), (signal.SIGTERM, grace_term),
                               (signal.SIGKILL, grace_kill)):
                self.signal_group(sig)
                try:
                    self.proc.wait(timeout=grace)
                    self.stop_signal = sig.name
                    break
                except subprocess.TimeoutExpired:
                    continue
        # children the node may have left in its group
        self.signal_group(signal.SIGKILL)
        if self._log is not None:
            self._log.close()
            self._log = None
        return self.proc.returncode


def posture_generator_process(log_dir, name="posture_generator", overrides=None):
    """The posture generator node, started with config/params/posture_generator.yaml (a copy
    keyed by `name` when it is renamed); not started yet: call .start()."""
    args = []
    params = PARAMS_DIR / "posture_generator.yaml"
    if name != "posture_generator" or overrides:
        params = params_file_for(params, "posture_generator", name, log_dir, overrides)
    args += ["--params-file", str(params)]
    if name != "posture_generator":
        args += ["-r", f"__node:={name}"]
    return NodeProcess("posture_generator.posture_generator_node", name, args, log_dir)


def contact_planner_process(log_dir, name="contact_planner", overrides=None):
    params = PARAMS_DIR / "contact_planner.yaml"
    if name != "contact_planner" or overrides:
        params = params_file_for(params, "contact_planner", name, log_dir, overrides)
    args = ["--params-file", str(params)]
    if name != "contact_planner":
        args += ["-r", f"__node:={name}"]
    return NodeProcess("contact_planner.contact_planner_node", name, args, log_dir)


# --------------------------------------------------------------------------------------------
# The test's own ROS side
# --------------------------------------------------------------------------------------------
class Collector:
    """Messages of one std_msgs/String topic, parsed as JSON, with waiting on a condition."""

    def __init__(self, node, topic, qos):
        from std_msgs.msg import String
        self.topic = topic
        self.raw: list[str] = []
        self.messages: list = []
        self._cond = threading.Condition()
        self.subscription = node.create_subscription(String, topic, self._on_message, qos)

    def _on_message(self, msg):
        with self._cond:
            self.raw.append(msg.data)
            try:
                self.messages.append(json.loads(msg.data))
            except ValueError:
                self.messages.append({"__invalid_json__": msg.data})
            self._cond.notify_all()

    def wait_for(self, predicate, timeout: float):
        """Wait until predicate(messages) is true; returns a copy of the messages (or raises)."""
        deadline = time.monotonic() + timeout
        with self._cond:
            while not predicate(self.messages):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"{self.topic}: condition not met within {timeout} s "
                                       f"({len(self.messages)} messages)")
                self._cond.wait(min(remaining, 0.5))
            return list(self.messages)

    def wait_matched(self, publishers=1, timeout=30.0):
        """Wait until the subscription is matched with `publishers` publishers (a volatile
        topic delivers nothing published before the match)."""
        deadline = time.monotonic() + timeout
        while self.subscription.get_publisher_count() < publishers:
            if time.monotonic() > deadline:
                raise TimeoutError(f"{self.topic}: {self.subscription.get_publisher_count()} "
                                   f"publishers matched within {timeout} s, wanted {publishers}")
            time.sleep(0.02)

    def snapshot(self) -> list:
        with self._cond:
            return list(self.messages)

    def clear(self):
        with self._cond:
            self.raw.clear()
            self.messages.clear()


class RosClient:
    """An rclpy context of its own, a node and a SingleThreadedExecutor spinning in a thread.

    Single-threaded, as README advises callers: rclpy 7.1 (Jazzy)'s MultiThreadedExecutor can
    hold a ready response for seconds (ros2/rclpy#1452, bench/bench_load.py). The callbacks here
    only store messages and set events."""

    _count = 0

    def __init__(self, name=None, domain_id=None):
        import rclpy
        RosClient._count += 1
        name = name or f"test_client_{os.getpid()}_{RosClient._count}"
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"  # read when the context starts
        self.domain_id = test_domain_id() if domain_id is None else domain_id
        self.context = Context()
        rclpy.init(context=self.context, domain_id=self.domain_id)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self._clients: dict = {}
        self._thread = threading.Thread(target=self._spin, name=f"{name}-spin", daemon=True)
        self._thread.start()

    def _spin(self):
        from rclpy.executors import ExternalShutdownException
        try:
            self.executor.spin()
        except (ExternalShutdownException, Exception):
            pass

    def client(self, srv_type, name):
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        return self._clients[key]

    def wait_for_service(self, srv_type, name, timeout=30.0, processes=()):
        """Wait until `name` is served; fail early (with the log) if a process died."""
        client = self.client(srv_type, name)
        deadline = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=0.25):
            for process in processes:
                if not process.alive():
                    raise RuntimeError(f"node died before serving {name}: {process.describe()}")
            if time.monotonic() > deadline:
                logs = "\n".join(p.describe() for p in processes)
                raise TimeoutError(f"{name} not available within {timeout} s\n{logs}")
        return client

    def call(self, srv_type, name, request, timeout=60.0):
        client = self.client(srv_type, name)
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(timeout):
            client.remove_pending_request(future)
            raise TimeoutError(f"{name}: no response within {timeout} s")
        return future.result()

    def subscribe(self, topic, qos) -> Collector:
        return Collector(self.node, topic, qos)

    def unsubscribe(self, collector: Collector):
        self.node.destroy_subscription(collector.subscription)

    def services_of_type(self, type_name):
        return sorted(n for n, types in self.node.get_service_names_and_types() if type_name in types)

    def close(self):
        import rclpy
        try:
            self.executor.shutdown(timeout_sec=2.0)
        except Exception:
            pass
        try:
            self.node.destroy_node()
        except Exception:
            pass
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)


def qos(depth=10, transient_local=False):
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=(DurabilityPolicy.TRANSIENT_LOCAL if transient_local
                                  else DurabilityPolicy.VOLATILE))


# --------------------------------------------------------------------------------------------
# Fixtures
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="session")
def ros_log_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("ros_nodes")


@pytest.fixture(scope="session")
def ros_client():
    client = RosClient()
    yield client
    client.close()


def generator_and_planner(client, log_dir, generator_name, planner_name):
    """For a module fixture: one posture generator and a planner that calls it alone, started
    and serving; yields {"generator", "planner"} and stops both, each required to exit cleanly."""
    from contact_planning_interfaces.srv import PlanContacts, SolvePosture
    service = f"/{generator_name}/solve_posture"
    generator = posture_generator_process(log_dir, generator_name)
    planner = contact_planner_process(log_dir, planner_name,
                                      overrides={"posture_services": [service]})
    processes = [generator, planner]
    started(processes, client, [(SolvePosture, service),
                                (PlanContacts, f"/{planner_name}/plan_contacts")])
    yield {"generator": generator, "planner": planner}
    for process in processes:
        assert process.stop() == 0, process.describe()


def event_collector(client, planner_name, depth=1000):
    """For a module fixture: a subscription to the planner's events, matched before use."""
    collector = client.subscribe(f"/{planner_name}/events", qos(depth=depth))
    collector.wait_matched(1)
    yield collector
    client.unsubscribe(collector)


def started(processes, client, services, timeout=60.0):
    """Start `processes` and wait for each of `services` [(srv_type, name)]; stops them all
    if one fails to come up."""
    try:
        for process in processes:
            process.start()
        for srv_type, name in services:
            client.wait_for_service(srv_type, name, timeout=timeout, processes=processes)
    except BaseException:
        for process in processes:
            process.stop()
        raise
    return processes
