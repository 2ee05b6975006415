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
  against minimal stand-ins of launch / launch_ros, so that the nodes it would start (package,
  executable, name, parameters) are checked against setup.py's entry points and the params files;
* every `ros2 service call <service> <type> "<yaml>"` of README.md is turned into the service's
  request message (rosidl classes, field by field), sent with rclpy, and must succeed; every
  `ros2 topic echo` names a topic the nodes publish, with the QoS its options ask for, and every
  `ros2 param describe` a parameter with a description.

Parameters rclpy declares by itself on every node (use_sim_time, start_type_description_service)
are not ours and are left out.
"""
from __future__ import annotations

import ast
import importlib
import importlib.util
import json
import re
import shlex
import sys
import time
import types

import pytest
import yaml

from contact_planning_interfaces.srv import PlanContacts, SolvePosture
from tests.support.ros_harness import (REPO, contact_planner_process, posture_generator_process,
                                       ros_client, ros_log_dir, started)  # noqa: F401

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


class _Stand:
    """A stand-in for a launch action: remembers its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


def load_launch_module():
    fakes = {"launch": types.ModuleType("launch"),
             "launch.actions": types.ModuleType("launch.actions"),
             "launch.substitutions": types.ModuleType("launch.substitutions"),
             "launch_ros": types.ModuleType("launch_ros"),
             "launch_ros.actions": types.ModuleType("launch_ros.actions")}
    fakes["launch"].LaunchDescription = lambda actions: list(actions)
    fakes["launch.actions"].DeclareLaunchArgument = _Stand
    fakes["launch.actions"].OpaqueFunction = _Stand
    fakes["launch.substitutions"].LaunchConfiguration = _LaunchConfiguration
    fakes["launch_ros.actions"].Node = _Stand
    saved = {name: sys.modules.get(name) for name in fakes}
    sys.modules.update(fakes)
    try:
        spec = importlib.util.spec_from_file_location("planning_launch", LAUNCH_FILE)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        for name, old in saved.items():
            if old is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = old
    return module


def launched_nodes(**given):
    module = load_launch_module()
    description = module.generate_launch_description()
    context = {a.args[0]: a.kwargs["default_value"] for a in description
               if isinstance(a, _Stand) and "default_value" in a.kwargs}
    context.update(given)
    (opaque,) = [a for a in description if "function" in a.kwargs]
    return opaque.kwargs["function"](context)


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


def test_readme_topic_echo_lines_name_published_topics(ros_client, nodes):
    from rclpy.qos import DurabilityPolicy
    echoes = readme_commands("ros2 topic echo ")
    assert echoes
    for command in echoes:
        words = shlex.split(command)
        topic = [w for w in words[3:] if w.startswith("/")][0]
        types_of_topic = None
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:  # discovery of the publishers
            types_of_topic = dict(ros_client.node.get_topic_names_and_types()).get(topic)
            if types_of_topic:
                break
            time.sleep(0.1)
        assert types_of_topic == ["std_msgs/msg/String"], f"{topic}: {types_of_topic}"
        if "--qos-durability" in words:
            wanted = words[words.index("--qos-durability") + 1]
            infos = ros_client.node.get_publishers_info_by_topic(topic)
            assert infos and all(
                (i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL)
                == (wanted == "transient_local") for i in infos), topic


def test_readme_param_describe_lines_name_declared_parameters(ros_client, nodes):
    lines = readme_commands("ros2 param describe ")
    assert lines
    for command in lines:
        _, _, _, node, *names = shlex.split(command)
        parameters = declared_parameters(ros_client, node.lstrip("/"))
        for name in names:
            assert name in parameters and parameters[name][0].description, command
