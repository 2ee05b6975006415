"""The programs a ROS user starts, started as the user starts them (issue 15).

Every process here runs in the README's shell: a bash with nothing but HOME, PATH and LANG after
`source env.sh` (``env_sh_environment``), so what passes here works for a user and nothing of the
test process's own paths helps. Checked, each over DDS with rclpy as a user's node would:

* every executable `ros2 pkg executables` lists for our packages (the console scripts under
  ros2_ws/install/lib/<pkg>/) is one of setup.py's entry points and is started here the way
  `ros2 run` starts it (the file itself, found through the ament index of AMENT_PREFIX_PATH);
* planning.launch.py's process list, read the way `ros2 launch` reads it (launch itself when
  importable, otherwise stand-ins that build the command lines as launch_ros does), started as
  launch starts it: two generators and the planner come up under their names, with the params
  files' values, and plan; each generator solves a posture that verifies independently;
* `replay` publishes the planner's bag back and a subscriber receives the plan's events again,
  `render` draws it, `demo` plans end to end;
* scripts/run_nodes.sh and docker/entrypoint.sh (the image's entry point, run outside Docker)
  start nodes that serve; env.sh can be sourced twice with the same result.
"""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import time
import uuid
from pathlib import Path

import pytest
import yaml

from contact_planning_interfaces.srv import PlanContacts, SolvePosture
from tests.support import launch_file
from tests.support.ros_harness import (MODEL_DIRS, REPO, NodeProcess, RosClient,
                                       env_sh_environment, installed_executable,
                                       installed_executables, private_domain_id, qos,
                                       ros_client, ros_log_dir, started)  # noqa: F401
from tests.support.verify_posture import validate_json, verify_posture

# package -> its source folder (setup.py) and its node's executable (named as the folder)
PACKAGES = {"posture_generator": "posture_generator_node",
            "contact_planner": "contact_planner_node"}
# every installed executable, and the test here that starts it
COVERED = {
    ("posture_generator", "posture_generator_node"): "test_each_launched_generator_solves",
    ("posture_generator", "demo"): "test_demo_plans_end_to_end",
    ("contact_planner", "contact_planner_node"): "test_launched_nodes_plan",
    ("contact_planner", "replay"): "test_replay_publishes_the_bag_again",
    ("contact_planner", "render"): "test_render_draws_the_bag",
    ("contact_planner", "recover_bag"): "test_recover_bag_finishes_a_cut_bag",
}
PLAN_SERVICE = "/contact_planner/plan_contacts"
EVENTS = "/contact_planner/events"
S1_PLAN = [["C1"], ["C1", "C2"], ["C2"]]
CALL_TIMEOUT = 600.0


@pytest.fixture(scope="module")
def shell_env(ros_log_dir):
    return env_sh_environment(log_dir=ros_log_dir)


@pytest.fixture(scope="module")
def recording_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("entry_point_recordings")


@pytest.fixture(scope="module")
def launch_arguments(recording_dir):
    return {"num_generators": "2", "recording_dir": str(recording_dir)}


@pytest.fixture(scope="module")
def processes(launch_arguments, shell_env, tmp_path_factory):
    return launch_file.process_list(launch_arguments, env=shell_env,
                                    params_dir=tmp_path_factory.mktemp("launch_params"))


@pytest.fixture(scope="module")
def launched(processes, ros_client, ros_log_dir, shell_env):
    nodes = [NodeProcess(None, f"launched_{p['name']}", log_dir=ros_log_dir, env=shell_env,
                         command=p["cmd"]) for p in processes]
    started(nodes, ros_client, [(SolvePosture, "/posture_generator/solve_posture"),
                                (SolvePosture, "/posture_generator_2/solve_posture"),
                                (PlanContacts, PLAN_SERVICE)], timeout=120)
    yield {p["name"]: node for p, node in zip(processes, nodes)}
    for node in nodes:
        node.stop()


@pytest.fixture(scope="module")
def planned(ros_client, launched):
    """One plan of s1 from the launched nodes: (request_id, plan, its events as received)."""
    rid = f"entry-{uuid.uuid4().hex[:8]}"
    events = ros_client.subscribe(EVENTS, qos(depth=1000))
    try:
        events.wait_matched(1)
        response = ros_client.call(PlanContacts, PLAN_SERVICE, PlanContacts.Request(
            request_json=json.dumps({"scenario": "seed_s1_one_platform", "strategy": "greedy",
                                     "request_id": rid})), timeout=CALL_TIMEOUT)
        assert response.success, f"{response.error_code}: {response.message}"
        received = events.wait_for(lambda ms: any(m.get("request_id") == rid
                                                  and m.get("kind") == "finished" for m in ms),
                                   timeout=60)
    finally:
        ros_client.unsubscribe(events)
    return rid, json.loads(response.plan_json), [m for m in received if m.get("request_id") == rid]


def load_params(path) -> dict:
    """A parameter file as launch or the stand-ins wrote it (launch_ros dumps tuples with a
    python tag, which rcl's parser reads as sequences)."""
    data = yaml.load(Path(path).read_text(encoding="utf-8"), Loader=yaml.FullLoader)
    return {key: list(value) if isinstance(value, tuple) else value
            for key, value in data["/**"]["ros__parameters"].items()}


def params_files(cmd: list) -> list:
    return [cmd[i + 1] for i, word in enumerate(cmd) if word == "--params-file"]


# --------------------------------------------------------------------------------------------
# The installed executables
# --------------------------------------------------------------------------------------------
@pytest.mark.parametrize("package, source_dir", PACKAGES.items())
def test_installed_executables_are_the_entry_points_and_each_is_tested(shell_env, package,
                                                                       source_dir):
    text = (REPO / source_dir / "setup.py").read_text(encoding="utf-8")
    entry_points = sorted(re.findall(r"['\"](\w+)\s*=\s*[\w.]+:\w+['\"]", text))
    listed = installed_executables(package, shell_env)
    assert listed == entry_points, f"{package}: installed {listed}, setup.py {entry_points}"
    untested = [name for name in listed if (package, name) not in COVERED]
    assert untested == [], f"{package}: executables no test starts: {untested}"
    for name in listed:
        first_line = installed_executable(package, name, shell_env).read_text().splitlines()[0]
        assert first_line == f"#!{REPO / '.venv' / 'bin' / 'python'}", (name, first_line)


# --------------------------------------------------------------------------------------------
# planning.launch.py, as ros2 launch reads and starts it
# --------------------------------------------------------------------------------------------
def test_launch_process_list(processes, shell_env, launch_arguments, tmp_path):
    assert [p["name"] for p in processes] == ["posture_generator", "posture_generator_2",
                                              "contact_planner"]
    for process in processes:
        package = "contact_planner" if process["name"] == "contact_planner" else "posture_generator"
        cmd = process["cmd"]
        assert cmd[0] == str(installed_executable(package, PACKAGES[package], shell_env))
        assert cmd[1:4] == ["--ros-args", "--log-level", "info"]
        assert cmd[4:7] == ["--ros-args", "-r", f"__node:={process['name']}"]
        (params,) = params_files(cmd)
        section = yaml.safe_load((REPO / "config" / "params" / f"{package}.yaml").read_text())
        expected = {k: v for k, v in section[package]["ros__parameters"].items() if v != []}
        for key in ("model_dirs", "scenario_dirs"):
            expected[key] = [str(REPO / d) for d in expected[key]]
        if package == "contact_planner":
            expected["recording_dir"] = launch_arguments["recording_dir"]
        assert load_params(params) == expected, process["name"]
    if launch_file.launch_available():
        # the stand-ins build the same command lines as launch does (parameter files aside)
        stand_ins = launch_file.stand_in_process_list(launch_arguments, shell_env, tmp_path)
        for real, stand_in in zip(processes, stand_ins, strict=True):
            assert [w for w in real["cmd"] if w not in params_files(real["cmd"])] == \
                [w for w in stand_in["cmd"] if w not in params_files(stand_in["cmd"])]
            assert [load_params(f) for f in params_files(real["cmd"])] == \
                [load_params(f) for f in params_files(stand_in["cmd"])]


def test_launched_nodes_are_on_the_graph_with_their_parameters(ros_client, launched):
    from rcl_interfaces.srv import GetParameters
    deadline = time.monotonic() + 30
    names = set()
    while time.monotonic() < deadline:
        names = {name for name, _ns in ros_client.node.get_node_names_and_namespaces()}
        if set(launched) <= names:
            break
        time.sleep(0.2)
    assert set(launched) <= names, names
    for node in ("posture_generator_2", "contact_planner"):
        service = f"/{node}/get_parameters"
        ros_client.wait_for_service(GetParameters, service, timeout=30)
        request = GetParameters.Request(names=["max_solve_time_s", "scenario_dirs"])
        values = ros_client.call(GetParameters, service, request, timeout=30).values
        assert values[0].double_value == 60.0, node
        assert list(values[1].string_array_value) == [str(REPO / "config" / "scenarios")], node


def test_each_launched_generator_solves(ros_client, launched):
    for name in ("posture_generator", "posture_generator_2"):
        rid = f"entry-{name}"
        response = ros_client.call(SolvePosture, f"/{name}/solve_posture", SolvePosture.Request(
            problem_json=json.dumps({"scenario": "seed_s1_one_platform",
                                     "contacts": ["C1", "C2"], "request_id": rid})),
            timeout=CALL_TIMEOUT)
        assert response.success, f"{name}: {response.error_code}: {response.message}"
        result = json.loads(response.result_json)
        assert result["status"] == "solved" and result["request_id"] == rid, result["status"]
        assert verify_posture(result, MODEL_DIRS) == [], name


def test_launched_nodes_plan(planned, recording_dir):
    rid, plan, events = planned
    validate_json(plan, "plan")
    assert plan["status"] == "goal_reached", plan["message"]
    assert plan["request_id"] == rid
    assert [p["contacts"] for p in plan["postures"]] == S1_PLAN
    assert events[0]["kind"] == "started" and events[-1]["kind"] == "finished"
    # the recording_dir:= launch argument reached the planner
    assert Path(plan["recording"]["path"]).parent == Path(recording_dir)


def test_replay_publishes_the_bag_again(ros_client, planned, shell_env):
    rid, plan, _live = planned
    bag = Path(plan["recording"]["path"])
    in_bag = [json.loads(text) for topic, text in bag_strings(bag) if topic == EVENTS]
    assert in_bag and all(m["request_id"] == rid for m in in_bag)
    # subscribed after the plan: whatever arrives with this request_id comes from the replay
    events = ros_client.subscribe(EVENTS, qos(depth=1000))
    try:
        replay = installed_executable("contact_planner", "replay", shell_env)
        out = subprocess.run([str(replay), str(bag), "--rate", "20", "--topics", EVENTS,
                              "--wait-for-subscribers", "30"], env=shell_env, cwd=str(REPO),
                             capture_output=True, text=True, timeout=180)
        assert out.returncode == 0, out.stdout + out.stderr
        received = events.wait_for(lambda ms: sum(m.get("request_id") == rid for m in ms)
                                   >= len(in_bag), timeout=30)
    finally:
        ros_client.unsubscribe(events)
    assert [m for m in received if m.get("request_id") == rid] == in_bag


def bag_strings(bag):
    """(topic, text) of the bag's std_msgs/String messages, read with mcap's own reader."""
    from mcap.reader import make_reader
    from rclpy.serialization import deserialize_message
    from std_msgs.msg import String
    with open(bag, "rb") as stream:
        for schema, channel, message in make_reader(stream).iter_messages():
            if schema.name == "std_msgs/msg/String":
                yield channel.topic, deserialize_message(message.data, String).data


def test_render_draws_the_bag(planned, shell_env, tmp_path):
    _rid, plan, _events = planned
    render = installed_executable("contact_planner", "render", shell_env)
    png = tmp_path / "plan.png"
    out = subprocess.run([str(render), plan["recording"]["path"], "-o", str(png)],
                         env=shell_env, cwd=str(REPO), capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    assert width >= 300 and height >= 300, (width, height)


def test_recover_bag_finishes_a_cut_bag(planned, shell_env, tmp_path):
    """The bag of the launched plan, cut as a SIGKILL leaves one (no summary, a chunk cut in
    two); recover_bag writes a finished copy whose events are the bag's first ones, in order."""
    from contact_planner.recording import is_finished
    _rid, plan, _events = planned
    data = Path(plan["recording"]["path"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[:len(data) * 9 // 10])
    assert not is_finished(cut)
    recover = installed_executable("contact_planner", "recover_bag", shell_env)
    out = subprocess.run([str(recover), str(cut)], env=shell_env, cwd=str(REPO),
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr
    copy = tmp_path / "cut.recovered.mcap"
    assert is_finished(copy), out.stdout
    original = [text for topic, text in bag_strings(plan["recording"]["path"]) if topic == EVENTS]
    recovered = [text for topic, text in bag_strings(copy) if topic == EVENTS]
    assert recovered and recovered == original[:len(recovered)], out.stdout


def test_demo_plans_end_to_end(shell_env, ros_log_dir):
    # its own nodes, named as the launched ones: on a domain of its own
    env = dict(shell_env, ROS_DOMAIN_ID=str(private_domain_id("demo")))
    demo = installed_executable("posture_generator", "demo", shell_env)
    out = subprocess.run([str(demo), "--scenario", "seed_s1_one_platform"], env=env,
                         cwd=str(REPO), capture_output=True, text=True, timeout=900,
                         start_new_session=True)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert re.search(r"^plan goal_reached \(greedy, seed_s1_one_platform\)", out.stdout, re.M), \
        out.stdout[-3000:]


# --------------------------------------------------------------------------------------------
# scripts/run_nodes.sh and the Docker image's entry point
# --------------------------------------------------------------------------------------------
def _clean_env(domain_id: int, log_dir) -> dict:
    """A bare environment, before any `source env.sh` (the scripts source it themselves)."""
    return {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/local/bin:/usr/bin:/bin",
            "LANG": os.environ.get("LANG", "C.UTF-8"), "ROS_DOMAIN_ID": str(domain_id),
            "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_LOG_DIR": str(log_dir),
            "PYTHONUNBUFFERED": "1"}


def _serves(process, domain_id, services, check):
    client = RosClient(domain_id=domain_id)
    try:
        for srv_type, name in services:
            client.wait_for_service(srv_type, name, timeout=120, processes=[process])
        check(client)
    finally:
        client.close()
        code = process.stop()
    return code


def _plans_s1(client):
    response = client.call(PlanContacts, PLAN_SERVICE, PlanContacts.Request(
        request_json=json.dumps({"scenario": "seed_s1_one_platform", "request_id": "run-nodes"})),
        timeout=CALL_TIMEOUT)
    assert response.success, response.message
    plan = json.loads(response.plan_json)
    assert plan["status"] == "goal_reached" and plan["request_id"] == "run-nodes"


def test_run_nodes_sh_starts_nodes_that_plan(ros_log_dir, tmp_path):
    domain_id = private_domain_id("run_nodes")
    process = NodeProcess(None, "run_nodes", log_dir=ros_log_dir,
                          env=_clean_env(domain_id, tmp_path),
                          command=["bash", str(REPO / "scripts" / "run_nodes.sh"), "2"])
    process.start()
    code = _serves(process, domain_id, [(SolvePosture, "/posture_generator/solve_posture"),
                                        (SolvePosture, "/posture_generator_2/solve_posture"),
                                        (PlanContacts, PLAN_SERVICE)], _plans_s1)
    assert process.stop_signal == "SIGINT", process.describe()
    assert code in (0, -signal.SIGINT, 128 + signal.SIGINT), process.describe()
    assert "Traceback" not in process.log_text(), process.describe()


def test_docker_entrypoint_runs_the_installed_executables(ros_log_dir, tmp_path):
    domain_id = private_domain_id("docker")
    executable = "ros2_ws/install/lib/posture_generator/posture_generator_node"
    process = NodeProcess(None, "docker_entrypoint", log_dir=ros_log_dir,
                          env=_clean_env(domain_id, tmp_path),
                          command=[str(REPO / "docker" / "entrypoint.sh"), executable,
                                   "--ros-args", "--params-file",
                                   "config/params/posture_generator.yaml"])
    process.start()

    def solves(client):
        response = client.call(SolvePosture, "/posture_generator/solve_posture",
                               SolvePosture.Request(problem_json=json.dumps(
                                   {"scenario": "seed_s1_one_platform", "contacts": ["C1"]})),
                               timeout=CALL_TIMEOUT)
        assert response.success, response.message
        assert json.loads(response.result_json)["status"] == "solved"

    _serves(process, domain_id, [(SolvePosture, "/posture_generator/solve_posture")], solves)
    assert process.stop_signal == "SIGINT" and process.returncode == 0, process.describe()


# --------------------------------------------------------------------------------------------
# env.sh itself
# --------------------------------------------------------------------------------------------
def test_env_sh_twice_is_env_sh_once():
    base = {"HOME": os.environ.get("HOME", "/root"), "PATH": "/usr/local/bin:/usr/bin:/bin"}
    # a prompt as an interactive shell has one (bash -c unsets PS1; the venv's activate
    # script, which env.sh sources, adds its prefix to the prompt once per activation then)
    script = ('set -euo pipefail; export PS1="$ "; source "$1"; env -0 > "$2"; '
              'source "$1"; env -0 > "$3"; cd /tmp && source "$1"; env -0 > "$4"')
    outs = [Path(f"/tmp/env_sh_{os.getpid()}_{i}") for i in range(3)]
    try:
        done = subprocess.run(["bash", "-c", script, "_", str(REPO / "env.sh"), *map(str, outs)],
                              env=base, cwd=str(REPO), capture_output=True, text=True, timeout=120)
        assert done.returncode == 0, done.stderr
        once, twice, elsewhere = (
            {k: v for k, v in (i.split("=", 1) for i in p.read_text().split("\0") if "=" in i)
             if k not in ("_", "PWD", "OLDPWD")} for p in outs)
    finally:
        for p in outs:
            p.unlink(missing_ok=True)
    assert twice == once
    assert elsewhere == once  # from any directory
    # colcon's workspace environment is there: the packages' egg-info directories
    python_path = once["PYTHONPATH"].split(":")
    for package in PACKAGES:
        assert str(REPO / "ros2_ws" / "build" / package) in python_path
        assert (REPO / "ros2_ws" / "build" / package / f"{package}.egg-info").is_dir()
    assert once["COLCON_PREFIX_PATH"] == str(REPO / "ros2_ws" / "install")
