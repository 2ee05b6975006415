"""What a ROS user relies on (issue 5): parameters, the launch file, the README's command lines.

Both nodes run in their own processes (tests/support/ros_harness.py), started as the README says
(`python -m ... --ros-args --params-file config/params/<node>.yaml`). Checked:

* every parameter each node declares (listed over the wire with rcl_interfaces' ListParameters /
  DescribeParameters / GetParameters, as `ros2 param list|describe|get` do) has a description,
  a range when it is a number, and a default in config/params/<node>.yaml, whose keys are all
  declared parameters (no typo goes unnoticed) and whose values are the ones the node runs with;
* contact_planner_node/launch/planning.launch.py, read with `ast` (launch is not installed here):
  its DeclareLaunchArgument names equal the keys of its ARGUMENTS table, every
  LaunchConfiguration it reads is declared, every argument mapped to a parameter names a
  parameter the nodes declare, and the others are documented as launch-only; then the file is run
  against minimal stand-ins of launch / launch_ros (tests/support/launch_file.py), so that the
  nodes it would start (package, executable, name, parameters) are checked against setup.py's
  entry points and the params files (test_entry_points.py starts them, read by launch itself
  when it is importable);
* every `ros2 service call <service> <type> "<yaml>"` of README.md is turned into the service's
  request message (rosidl classes, field by field), sent with rclpy, and must succeed; every
  `ros2 topic echo` line is done as the line does it: a new participant subscribes with the QoS
  Jazzy's ros2topic chooses for those options (``echo_qos``; compared with ros2topic's own
  choice when ros2topic is importable) and must receive what the line is for, by request_id: on
  a transient-local topic, subscribed after the plan, that plan; on a volatile one, the plan's
  events; every `ros2 param describe` names a parameter with a description.

Parameters rclpy declares by itself on every node (use_sim_time, start_type_description_service)
are not ours and are left out.
"""
from __future__ import annotations

import ast
import importlib
import json
import re
import shlex
import time
import uuid

import pytest
import yaml

from contact_planning_interfaces.srv import PlanContacts, SolvePosture
from tests.support import launch_file
from tests.support.ros_harness import (REPO, RosClient, contact_planner_process,
                                       posture_generator_process, ros_client, ros_log_dir,
                                       started)  # noqa: F401

NODES = ("posture_generator", "contact_planner")
PARAMS_DIR = REPO / "config" / "params"
LAUNCH_FILE = REPO / "contact_planner_node" / "launch" / "planning.launch.py"
README = REPO / "README.md"
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}
CALL_TIMEOUT = 600.0


@pytest.fixture(scope="module")
def nodes(ros_client, ros_log_dir):
    generator = posture_generator_process(ros_log_dir)
    planner = contact_planner_process(ros_log_dir)
    processes = [generator, planner]
    started(processes, ros_client, [(SolvePosture, "/posture_generator/solve_posture"),
                                    (PlanContacts, "/contact_planner/plan_contacts")])
    yield {"posture_generator": generator, "contact_planner": planner}
    for process in processes:
        process.stop()


# --------------------------------------------------------------------------------------------
# Parameters over the wire
# --------------------------------------------------------------------------------------------
_parameters_cache: dict = {}


def declared_parameters(client, node: str) -> dict:
    """{name: (descriptor, value)} of every parameter `node` declares (rclpy's own left out)."""
    if node in _parameters_cache:
        return _parameters_cache[node]
    from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters
    for srv, suffix in ((ListParameters, "list_parameters"),
                        (DescribeParameters, "describe_parameters"),
                        (GetParameters, "get_parameters")):
        client.wait_for_service(srv, f"/{node}/{suffix}", timeout=30)
    listing = ListParameters.Request()
    listing.depth = ListParameters.Request.DEPTH_RECURSIVE
    names = client.call(ListParameters, f"/{node}/list_parameters", listing, timeout=30).result.names
    names = sorted(n for n in names if n not in RCLPY_OWN and not n.startswith("qos_overrides."))
    describe = DescribeParameters.Request()
    describe.names = names
    descriptors = client.call(DescribeParameters, f"/{node}/describe_parameters", describe,
                              timeout=30).descriptors
    assert [d.name for d in descriptors] == names, f"{node}: DescribeParameters failed"
    values = []
    for name in names:  # one by one: a declared but unset parameter fails the whole request
        get = GetParameters.Request()
        get.names = [name]
        got = client.call(GetParameters, f"/{node}/get_parameters", get, timeout=30).values
        values.append(got[0] if got else None)
    _parameters_cache[node] = {n: (d, v) for n, d, v in zip(names, descriptors, values)}
    return _parameters_cache[node]


def params_file(node: str) -> dict:
    data = yaml.safe_load((PARAMS_DIR / f"{node}.yaml").read_text(encoding="utf-8"))
    return data[node]["ros__parameters"]


def python_value(value):
    """An rcl_interfaces/ParameterValue as a Python value (None when not set)."""
    from rcl_interfaces.msg import ParameterType as T
    field = {T.PARAMETER_BOOL: "bool_value", T.PARAMETER_INTEGER: "integer_value",
             T.PARAMETER_DOUBLE: "double_value", T.PARAMETER_STRING: "string_value",
             T.PARAMETER_BYTE_ARRAY: "byte_array_value", T.PARAMETER_BOOL_ARRAY: "bool_array_value",
             T.PARAMETER_INTEGER_ARRAY: "integer_array_value",
             T.PARAMETER_DOUBLE_ARRAY: "double_array_value",
             T.PARAMETER_STRING_ARRAY: "string_array_value"}.get(value.type)
    if field is None:
        return None
    result = getattr(value, field)
    return list(result) if field.endswith("array_value") else result


@pytest.mark.parametrize("node", NODES)
def test_every_parameter_has_a_description(ros_client, nodes, node):
    parameters = declared_parameters(ros_client, node)
    assert parameters, f"{node} declares no parameters"
    missing = [n for n, (d, _) in parameters.items() if not d.description.strip()]
    assert missing == [], f"{node}: parameters without a description: {missing}"


@pytest.mark.parametrize("node", NODES)
def test_every_number_parameter_has_a_range(ros_client, nodes, node):
    from rcl_interfaces.msg import ParameterType as T
    parameters = declared_parameters(ros_client, node)
    missing = [n for n, (d, _) in parameters.items()
               if d.type == T.PARAMETER_INTEGER and not d.integer_range
               or d.type == T.PARAMETER_DOUBLE and not d.floating_point_range]
    assert missing == [], f"{node}: number parameters without a range: {missing}"


@pytest.mark.parametrize("node", NODES)
def test_every_parameter_has_a_default_in_config(ros_client, nodes, node):
    declared = set(declared_parameters(ros_client, node))
    in_file = set(params_file(node))
    assert sorted(declared - in_file) == [], \
        f"parameters of {node} without a default in config/params/{node}.yaml"
    assert sorted(in_file - declared) == [], \
        f"keys of config/params/{node}.yaml that {node} does not declare"


@pytest.mark.parametrize("node", NODES)
def test_nodes_run_with_the_params_files_values(ros_client, nodes, node):
    parameters = declared_parameters(ros_client, node)
    for name, expected in params_file(node).items():
        if expected == []:
            # an empty list in a parameter file has no type: the parameter stays unset
            assert parameters[name][1] is None or python_value(parameters[name][1]) in ([], None)
            continue
        actual = python_value(parameters[name][1])
        if isinstance(expected, float):
            assert actual == pytest.approx(expected), name
        else:
            assert actual == expected, name


# --------------------------------------------------------------------------------------------
# The launch file
# --------------------------------------------------------------------------------------------
def launch_tree():
    return ast.parse(LAUNCH_FILE.read_text(encoding="utf-8"))


def calls_named(tree, name: str) -> list:
    return [n for n in ast.walk(tree) if isinstance(n, ast.Call)
            and (getattr(n.func, "id", None) == name or getattr(n.func, "attr", None) == name)]


def launch_arguments(tree) -> dict:
    """{argument name: its DeclareLaunchArgument keywords}."""
    out = {}
    for call in calls_named(tree, "DeclareLaunchArgument"):
        name = ast.literal_eval(call.args[0])
        out[name] = {k.arg: k.value for k in call.keywords}
    return out


def argument_table(tree) -> dict:
    for node in tree.body:
        if isinstance(node, ast.Assign) and [t.id for t in node.targets] == ["ARGUMENTS"]:
            return ast.literal_eval(node.value)
    raise AssertionError("planning.launch.py has no ARGUMENTS table")


def test_launch_arguments_match_the_declared_parameters(ros_client, nodes):
    tree = launch_tree()
    arguments = launch_arguments(tree)
    table = argument_table(tree)
    assert set(arguments) == set(table), "DeclareLaunchArgument names != ARGUMENTS keys"
    for name, keywords in arguments.items():
        assert "description" in keywords and ast.literal_eval(keywords["description"]).strip()
        assert "default_value" in keywords, name
    used = {ast.literal_eval(c.args[0]) for c in calls_named(tree, "LaunchConfiguration")
            if c.args and isinstance(c.args[0], ast.Constant)}
    assert used - set(arguments) == set(), "LaunchConfiguration of undeclared arguments"
    # arguments read through the table (LaunchConfiguration(argument)) are all of its entries
    docstring = ast.get_docstring(tree)
    for name, target in table.items():
        assert re.search(rf"^\s+{name}\s", docstring, re.M), f"{name} is not documented"
        if target is None:
            continue
        node_names, parameter = target
        for node in node_names:
            assert parameter in declared_parameters(ros_client, node), \
                f"launch argument {name} sets {node}'s {parameter}, which it does not declare"
    # the arguments: number of generators, scenario directories, log level (recording
    # directory: only once the planner declares a recording_dir parameter)
    assert {"num_generators", "scenario_dirs", "log_level", "config_dir"} <= set(table)
    if "recording_dir" in declared_parameters(ros_client, "contact_planner"):
        assert table.get("recording_dir") == (("contact_planner",), "recording_dir")


def launched_nodes(**given):
    return launch_file.stand_in_nodes(**given)


def console_scripts(package_dir: str) -> set:
    text = (REPO / package_dir / "setup.py").read_text(encoding="utf-8")
    return set(re.findall(r"['\"](\w+)\s*=\s*[\w.]+:\w+['\"]", text))


def test_launch_file_starts_the_documented_nodes(tmp_path):
    started_nodes = launched_nodes(num_generators="3", config_dir=str(REPO / "config"))
    names = [n.kwargs["name"] for n in started_nodes]
    assert names == ["posture_generator", "posture_generator_2", "posture_generator_3",
                     "contact_planner"]
    scripts = {"posture_generator": console_scripts("posture_generator_node"),
               "contact_planner": console_scripts("contact_planner_node")}
    for node in started_nodes:
        package, executable = node.kwargs["package"], node.kwargs["executable"]
        assert executable in scripts[package], f"{package} has no entry point {executable}"
        assert node.kwargs["ros_arguments"] == ["--log-level", "info"]
        (parameters,) = node.kwargs["parameters"]
        section = params_file(package)
        # every parameter file entry is passed (empty lists mean unset and are left out)
        assert set(parameters) == {k for k, v in section.items() if v != []}
        for key in ("model_dirs", "scenario_dirs"):
            assert parameters[key] == [str(REPO / d) for d in section[key]]
    # scenario_dirs:= and log_level:= reach every node
    elsewhere = str(tmp_path)
    for node in launched_nodes(scenario_dirs=f"{elsewhere}, {REPO / 'config' / 'scenarios'}",
                               log_level="debug", config_dir=str(REPO / "config")):
        (parameters,) = node.kwargs["parameters"]
        assert parameters["scenario_dirs"] == [elsewhere, str(REPO / "config" / "scenarios")]
        assert node.kwargs["ros_arguments"] == ["--log-level", "debug"]
    with pytest.raises(ValueError):
        launched_nodes(num_generators="0", config_dir=str(REPO / "config"))


# --------------------------------------------------------------------------------------------
# README command lines
# --------------------------------------------------------------------------------------------
def readme_commands(prefix: str) -> list:
    """Every command line of README.md starting with `prefix` (backslash continuations joined)."""
    lines = README.read_text(encoding="utf-8").splitlines()
    commands, index = [], 0
    while index < len(lines):
        line = lines[index].strip()
        if line.startswith(prefix):
            command = line
            while command.endswith("\\") and index + 1 < len(lines):
                index += 1
                command = command[:-1].rstrip() + " " + lines[index].strip()
            commands.append(command)
        index += 1
    return commands


def service_calls() -> list:
    calls = []
    for command in readme_commands("ros2 service call "):
        words = shlex.split(command)
        assert len(words) == 6, f"expected: ros2 service call <name> <type> \"<yaml>\": {command}"
        calls.append((words[3], words[4], words[5]))
    return calls


def message_from(message_class, data: dict):
    """A rosidl message from a dict of field: value (nested dicts become nested messages)."""
    message = message_class()
    fields = message_class.get_fields_and_field_types()
    for key, value in (data or {}).items():
        assert key in fields, f"{message_class.__name__} has no field {key!r} (has {list(fields)})"
        if isinstance(value, dict):
            value = message_from(type(getattr(message, key)), value)
        setattr(message, key, value)
    return message


def service_class(type_name: str):
    package, kind, name = type_name.split("/")
    assert kind == "srv", type_name
    return getattr(importlib.import_module(f"{package}.srv"), name)


def test_readme_has_service_calls():
    calls = service_calls()
    names = {name for name, _, _ in calls}
    assert {"/contact_planner/plan_contacts", "/posture_generator/solve_posture"} <= names
    assert any("panda_ur5_box_handover" in text for _, _, text in calls)


@pytest.mark.parametrize("service, type_name, text", service_calls(),
                         ids=[f"{i}-{c[0].rsplit('/', 1)[-1]}"
                              for i, c in enumerate(service_calls())])
def test_readme_service_call_succeeds(ros_client, nodes, service, type_name, text):
    srv = service_class(type_name)
    data = yaml.safe_load(text)
    assert isinstance(data, dict), f"not a YAML mapping of fields: {text}"
    request = message_from(srv.Request, data)
    ros_client.wait_for_service(srv, service, timeout=60, processes=list(nodes.values()))
    response = ros_client.call(srv, service, request, timeout=CALL_TIMEOUT)
    assert response.success, f"{service}: {response.error_code}: {response.message}"
    if srv is PlanContacts:
        assert json.loads(response.plan_json)["status"] == "goal_reached", response.message
    if srv is SolvePosture:
        assert json.loads(response.result_json)["status"] == "solved", response.message


# `ros2 topic echo [options] <topic>`: the options of Jazzy's ros2topic that take a value
ECHO_QOS_OPTIONS = ("--qos-profile", "--qos-depth", "--qos-history", "--qos-reliability",
                    "--qos-durability", "--qos-liveliness",
                    "--qos-liveliness-lease-duration-seconds")
ECHO_FLAGS = ("--csv", "--full-length", "--no-arr", "--no-str", "--flow-style",
              "--no-lost-messages", "--raw", "--once", "--include-message-info", "-i", "-f", "-l")


def echo_line(command: str) -> tuple:
    """(topic, {option: value}) of a `ros2 topic echo` line (unknown options fail)."""
    words = shlex.split(command)[3:]
    options, positional, index = {}, [], 0
    while index < len(words):
        word = words[index]
        if word in ECHO_QOS_OPTIONS:
            options[word] = words[index + 1]
            index += 2
            continue
        assert not word.startswith("-") or word in ECHO_FLAGS, f"{command}: option {word}?"
        if not word.startswith("-"):
            positional.append(word)
        index += 1
    assert positional and positional[0].startswith("/"), command
    return positional[0], options


def echo_qos(options: dict, publishers) -> "QoSProfile":
    """The QoS `ros2 topic echo` subscribes with (ros2topic/verb/echo.py choose_qos, jazzy):
    with any --qos-* option other than --qos-profile, the --qos-profile preset (default
    sensor_data: best effort, volatile, depth 5) with those options applied; without, the preset
    made reliable if every publisher is, and transient-local if every publisher is."""
    from rclpy.duration import Duration
    from rclpy.qos import (QoSDurabilityPolicy, QoSHistoryPolicy, QoSLivelinessPolicy,
                           QoSPresetProfiles, QoSProfile, QoSReliabilityPolicy)
    preset = QoSPresetProfiles.get_from_short_key(options.get("--qos-profile", "sensor_data"))
    profile = QoSProfile(**{name: getattr(preset, name) for name in (  # a copy, not the preset
        "history", "depth", "reliability", "durability", "lifespan", "deadline", "liveliness",
        "liveliness_lease_duration", "avoid_ros_namespace_conventions")})
    if set(options) - {"--qos-profile"}:
        if "--qos-history" in options:
            profile.history = QoSHistoryPolicy.get_from_short_key(options["--qos-history"])
        if "--qos-durability" in options:
            profile.durability = QoSDurabilityPolicy.get_from_short_key(options["--qos-durability"])
        if "--qos-reliability" in options:
            profile.reliability = QoSReliabilityPolicy.get_from_short_key(
                options["--qos-reliability"])
        if "--qos-liveliness" in options:
            profile.liveliness = QoSLivelinessPolicy.get_from_short_key(options["--qos-liveliness"])
        lease = float(options.get("--qos-liveliness-lease-duration-seconds", 0) or 0)
        if lease > 0:
            profile.liveliness_lease_duration = Duration(seconds=lease)
        depth = int(options.get("--qos-depth", 0) or 0)
        if depth > 0:
            profile.depth = depth
        elif profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 0:
            profile.depth = 1
        return profile
    if publishers:
        reliable = all(p.qos_profile.reliability == QoSReliabilityPolicy.RELIABLE
                       for p in publishers)
        transient = all(p.qos_profile.durability == QoSDurabilityPolicy.TRANSIENT_LOCAL
                        for p in publishers)
        profile.reliability = (QoSReliabilityPolicy.RELIABLE if reliable
                               else QoSReliabilityPolicy.BEST_EFFORT)
        profile.durability = (QoSDurabilityPolicy.TRANSIENT_LOCAL if transient
                              else QoSDurabilityPolicy.VOLATILE)
    return profile


def ros2topic_echo_qos(command: str, node):
    """The QoS ros2topic itself chooses, when it is importable (by hand; not in CI)."""
    import argparse
    from ros2topic.verb.echo import EchoVerb
    parser = argparse.ArgumentParser()
    verb = EchoVerb()
    verb.add_arguments(parser, "ros2 topic echo")
    return verb.choose_qos(node, parser.parse_args(shlex.split(command)[3:]))


def topic_publishers(client, topic: str, timeout=30.0) -> list:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:  # discovery of the publishers
        infos = client.node.get_publishers_info_by_topic(topic)
        if infos:
            return infos
        time.sleep(0.1)
    raise AssertionError(f"{topic}: no publisher within {timeout} s")


def plan_quickly(client, request_id: str) -> dict:
    response = client.call(PlanContacts, "/contact_planner/plan_contacts", PlanContacts.Request(
        request_json=json.dumps({"scenario": "seed_s1_one_platform", "request_id": request_id,
                                 "budgets": {"max_postures": 2}})), timeout=CALL_TIMEOUT)
    assert response.success, f"{response.error_code}: {response.message}"
    return json.loads(response.plan_json)


def test_readme_echoes_the_plan_topic_transient_local():
    lines = [echo_line(c) for c in readme_commands("ros2 topic echo ")]
    assert ("/contact_planner/plan" in [topic for topic, _ in lines]
            and any(o.get("--qos-durability") == "transient_local" for _, o in lines))


@pytest.mark.parametrize("command", readme_commands("ros2 topic echo "))
def test_readme_topic_echo_line_receives(ros_client, nodes, command):
    """Done as the line does it: a subscription with the QoS ros2topic would choose for it;
    on a transient-local one it is made after the plan (a late subscriber) and must still get
    that plan; on a volatile one it is made before and must get the plan's events."""
    from rclpy.qos import DurabilityPolicy
    from std_msgs.msg import String
    topic, options = echo_line(command)
    publishers = topic_publishers(ros_client, topic)
    assert {p.topic_type for p in publishers} == {"std_msgs/msg/String"}, topic
    profile = echo_qos(options, publishers)
    try:
        assert ros2topic_echo_qos(command, ros_client.node) == profile, command
    except ImportError:
        pass  # ros2cli is not on PyPI: the test's reading of it stands alone
    rid = f"echo-{uuid.uuid4().hex[:8]}"
    received = []
    echo = None  # `ros2 topic echo` is a new process: a participant of its own, new to the graph

    def subscribe():
        nonlocal echo
        echo = RosClient(name=f"echo_{rid.replace('-', '_')}")
        return echo.node.create_subscription(String, topic, lambda m: received.append(m.data),
                                             profile)

    if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL:
        plan = plan_quickly(ros_client, rid)
        subscription = subscribe()   # late: the plan was published before it existed
        kinds = None                 # the plan itself
    else:
        subscription = subscribe()
        deadline = time.monotonic() + 30
        while subscription.get_publisher_count() < len(publishers):
            assert time.monotonic() < deadline, f"{topic}: not matched"
            time.sleep(0.05)
        plan = plan_quickly(ros_client, rid)
        kinds = ("finished",)        # the plan's events, up to the last one

    def wanted():
        return any(m.get("request_id") == rid and (kinds is None or m.get("kind") in kinds)
                   for m in map(json.loads, list(received)))

    try:
        deadline = time.monotonic() + 30
        while not wanted():
            assert time.monotonic() < deadline, (
                f"{command}: nothing of request {rid} received with {profile} "
                f"({len(received)} messages of other requests)")
            time.sleep(0.05)
    finally:
        echo.close()
    if topic == "/contact_planner/plan":
        (same,) = [json.loads(t) for t in received if json.loads(t).get("request_id") == rid]
        assert same == plan


def test_readme_param_describe_lines_name_declared_parameters(ros_client, nodes):
    lines = readme_commands("ros2 param describe ")
    assert lines
    for command in lines:
        _, _, _, node, *names = shlex.split(command)
        parameters = declared_parameters(ros_client, node.lstrip("/"))
        for name in names:
            assert name in parameters and parameters[name][0].description, command
