"""Launch the planning suite: N posture generators and the contact planner (full ROS install).

    ros2 launch contact_planner planning.launch.py [num_generators:=2]
        [scenario_dirs:=/path/a,/path/b] [log_level:=info] [config_dir:=/path/to/config]

The same entry points (console scripts of posture_generator and contact_planner) and the same
parameter files (config/params/posture_generator.yaml, config/params/contact_planner.yaml) as
`python -m ... --ros-args --params-file ...` and the tests use. Generators are named
posture_generator, posture_generator_2, ... and serve /<name>/solve_posture; each gets the
values of the posture_generator section (passed by name, so renamed nodes get them too). The
planner finds them by type (unless the params file lists posture_services).

Arguments:
  num_generators  number of posture generator nodes (default 1)
  scenario_dirs   comma-separated scenario directories for every node (the scenario_dirs
                  parameter; default: the params files' value)
  log_level       log level of every node (debug, info, warn, error, fatal; default info)
  config_dir      the directory holding params/ (default: $CONTACT_PLANNING_ROOT/config, else
                  the repository this file belongs to)
"""
import os
from pathlib import Path

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def _default_config_dir() -> str:
    root = os.environ.get("CONTACT_PLANNING_ROOT")
    if root:
        return os.path.join(root, "config")
    # <repo>/contact_planner_node/launch/planning.launch.py (a symlink-install points here)
    return str(Path(os.path.realpath(__file__)).parents[2] / "config")


def _parameters(config_dir: str, node: str) -> dict:
    """The `node` section of <config_dir>/params/<node>.yaml; empty lists dropped (they mean
    unset); relative model_dirs / scenario_dirs made absolute against config_dir's parent (the
    root the nodes resolve them against in a checkout), so an installed node finds them too."""
    path = os.path.join(config_dir, "params", f"{node}.yaml")
    with open(path, encoding="utf-8") as stream:
        params = dict(yaml.safe_load(stream)[node]["ros__parameters"])
    root = Path(config_dir).resolve().parent
    for key in ("model_dirs", "scenario_dirs"):
        if key in params:
            params[key] = [str(root / d) for d in params[key]]  # absolute entries stay as they are
    return {k: v for k, v in params.items() if v != []}


def _nodes(context, *args, **kwargs):
    count = int(LaunchConfiguration("num_generators").perform(context))
    if count < 1:
        raise ValueError("num_generators must be at least 1")
    config_dir = LaunchConfiguration("config_dir").perform(context)
    log_level = LaunchConfiguration("log_level").perform(context)
    scenario_dirs = [d.strip() for d in
                     LaunchConfiguration("scenario_dirs").perform(context).split(",") if d.strip()]

    generator_params = _parameters(config_dir, "posture_generator")
    planner_params = _parameters(config_dir, "contact_planner")
    if scenario_dirs:
        scenario_dirs = [os.path.abspath(d) for d in scenario_dirs]
        generator_params["scenario_dirs"] = scenario_dirs
        planner_params["scenario_dirs"] = scenario_dirs

    names = ["posture_generator"] + [f"posture_generator_{i}" for i in range(2, count + 1)]
    actions = [Node(package="posture_generator", executable="posture_generator_node", name=name,
                    parameters=[generator_params], ros_arguments=["--log-level", log_level],
                    output="screen", emulate_tty=True)
               for name in names]
    actions.append(Node(package="contact_planner", executable="contact_planner_node",
                        name="contact_planner", parameters=[planner_params],
                        ros_arguments=["--log-level", log_level], output="screen",
                        emulate_tty=True))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("num_generators", default_value="1",
                              description="Number of posture generator nodes."),
        DeclareLaunchArgument("scenario_dirs", default_value="",
                              description="Comma-separated scenario directories (the nodes' "
                                          "scenario_dirs parameter); empty: the params files'."),
        DeclareLaunchArgument("log_level", default_value="info",
                              description="Log level of every node."),
        DeclareLaunchArgument("config_dir", default_value=_default_config_dir(),
                              description="Directory holding params/posture_generator.yaml and "
                                          "params/contact_planner.yaml."),
        OpaqueFunction(function=_nodes),
    ])
