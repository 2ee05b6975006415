"""The processes contact_planner_node/launch/planning.launch.py starts, read as `ros2 launch` does.

``process_list(arguments)`` gives, for the launch arguments given (`name:=value` as strings),
every process the launch file would start: its node name and its command line, as launch_ros
builds it (the installed console script that ExecutableInPackage resolves, ``--ros-args`` with
the node's ros_arguments, then ``--ros-args -r __node:=<name> --params-file <a YAML file of the
node's parameters>``).

* With ``launch`` and ``launch_ros`` importable (a full ROS install, or their jazzy sources on
  PYTHONPATH), the launch file is included and visited by launch itself, exactly as a
  LaunchService does, and each process's final command is taken from launch's own
  ``ExecuteLocal.prepare`` (the process is not started: the action's execute stops there).
* Without them (the PyPI wheels, CI), the file is executed against minimal stand-ins of
  launch / launch_ros that record the actions, and the command lines are built from the Node
  actions' arguments the way launch_ros's Node does (``stand_in_process_list``); with launch
  importable, tests/integration/test_entry_points.py checks the two agree.

The nodes can then be started from those command lines (tests/integration/test_entry_points.py).
"""
from __future__ import annotations

import importlib.util
import os
import sys
import tempfile
import types
from pathlib import Path

import yaml

from tests.support.ros_harness import REPO, installed_executable

LAUNCH_FILE = REPO / "contact_planner_node" / "launch" / "planning.launch.py"


def launch_available() -> bool:
    return all(importlib.util.find_spec(name) is not None for name in ("launch", "launch_ros"))


# --------------------------------------------------------------------------------------------
# With launch itself
# --------------------------------------------------------------------------------------------
def launch_process_list(arguments: dict, path: Path = LAUNCH_FILE) -> list:
    """[{"name", "cmd"}] of every process launch would start (launch and launch_ros needed)."""
    from launch import LaunchContext
    from launch.actions import IncludeLaunchDescription
    from launch.actions.execute_local import ExecuteLocal
    from launch.launch_description_sources import PythonLaunchDescriptionSource

    prepared = []

    def prepare_only(action, context):
        action.prepare(context)  # what ExecuteLocal.execute computes before it starts anything
        cmd = list(action.process_details["cmd"])
        prepared.append({"name": node_name(cmd), "cmd": cmd})
        return None

    include = IncludeLaunchDescription(PythonLaunchDescriptionSource(str(path)),
                                       launch_arguments=list(arguments.items()))
    context = LaunchContext()
    original = ExecuteLocal.execute
    ExecuteLocal.execute = prepare_only
    try:
        _visit(include, context)
    finally:
        ExecuteLocal.execute = original
    return prepared


def node_name(cmd: list) -> str:
    """The node name a command line gives (its last ``-r __node:=<name>``)."""
    names = [word.split(":=", 1)[1] for word in cmd if word.startswith("__node:=")]
    assert names, f"no __node:= in {cmd}"
    return names[-1]


def _visit(entity, context):
    """What LaunchService does with each entity: visit it, then what it returns, in order."""
    for sub in entity.visit(context) or []:
        _visit(sub, context)


# --------------------------------------------------------------------------------------------
# Without launch: stand-ins
# --------------------------------------------------------------------------------------------
class Stand:
    """A stand-in for a launch action: remembers its arguments."""

    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class _LaunchConfiguration:
    def __init__(self, name):
        self.name = name

    def perform(self, context):
        return context[self.name]


def load_with_stand_ins(path: Path = LAUNCH_FILE):
    """The launch file as a module, its launch / launch_ros imports bound to stand-ins."""
    fakes = {"launch": types.ModuleType("launch"),
             "launch.actions": types.ModuleType("launch.actions"),
             "launch.substitutions": types.ModuleType("launch.substitutions"),
             "launch_ros": types.ModuleType("launch_ros"),
             "launch_ros.actions": types.ModuleType("launch_ros.actions")}
    fakes["launch"].LaunchDescription = lambda actions: list(actions)
    fakes["launch.actions"].DeclareLaunchArgument = Stand
    fakes["launch.actions"].OpaqueFunction = Stand
    fakes["launch.substitutions"].LaunchConfiguration = _LaunchConfiguration
    fakes["launch_ros.actions"].Node = Stand
    saved = {name: sys.modules.get(name) for name in fakes}
    sys.modules.update(fakes)
    try:
        spec = importlib.util.spec_from_file_location("planning_launch", path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        for name, old in saved.items():
            if old is None:
                sys.modules.pop(name, None)
            else:
                sys.modules[name] = old
    return module


def stand_in_nodes(path: Path = LAUNCH_FILE, **given) -> list:
    """The Node actions (stand-ins) the launch file returns for launch arguments `given`."""
    description = load_with_stand_ins(path).generate_launch_description()
    context = {a.args[0]: a.kwargs["default_value"] for a in description
               if isinstance(a, Stand) and "default_value" in a.kwargs}
    context.update(given)
    (opaque,) = [a for a in description if "function" in a.kwargs]
    return opaque.kwargs["function"](context)


def stand_in_process_list(arguments: dict, env=None, params_dir=None,
                          path: Path = LAUNCH_FILE) -> list:
    """[{"name", "cmd"}] built from the stand-in Node actions as launch_ros's Node builds its
    command (launch_ros/actions/node.py, jazzy): the executable of the package (as `ros2 run`
    finds it), ``--ros-args`` + ros_arguments, ``--ros-args -r __node:=<name>``, and one
    ``--params-file`` per parameter dict, written as ``{"/**": {"ros__parameters": ...}}``."""
    env = os.environ if env is None else env
    params_dir = Path(params_dir or tempfile.mkdtemp(prefix="launch_params_"))
    processes = []
    for node in stand_in_nodes(path, **arguments):
        kw = node.kwargs
        cmd = [str(installed_executable(kw["package"], kw["executable"], env))]
        cmd += list(kw.get("arguments") or [])
        if kw.get("ros_arguments") is not None:
            cmd += ["--ros-args", *kw["ros_arguments"]]
        cmd += ["--ros-args", "-r", f"__node:={kw['name']}"]
        for index, params in enumerate(kw.get("parameters") or []):
            file = params_dir / f"{kw['name']}_{index}.yaml"
            file.write_text(yaml.dump({"/**": {"ros__parameters": params}},
                                      default_flow_style=False), encoding="utf-8")
            cmd += ["--params-file", str(file)]
        processes.append({"name": kw["name"], "cmd": cmd})
    return processes


def process_list(arguments: dict, env=None, params_dir=None) -> list:
    """The launch file's processes, by launch itself when importable, else by the stand-ins."""
    if launch_available():
        return launch_process_list(arguments)
    return stand_in_process_list(arguments, env, params_dir)
