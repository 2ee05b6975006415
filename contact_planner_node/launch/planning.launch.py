"""Launch the planning suite: N posture generators and the contact planner (full ROS install).

    ros2 launch contact_planner planning.launch.py [num_generators:=2]
        [scenario_dirs:=/path/a,/path/b] [log_level:=info] [config_dir:=/path/to/config]

The same entry points (console scripts of posture_generator and contact_planner) and the same
parameter files (config/params/posture_generator.yaml, config/params/contact_planner.yaml) as
`python -m ... --ros-args --params-file ...` and the tests use. Generators are named
posture_generator, posture_generator_2, ... and serve /<name>/solve_posture; each gets the
values of the posture_generator section (passed by name, so renamed nodes get them too). The
planner finds them by type (unless the params file lists posture_services).

Arguments and what they set (ARGUMENTS below is the machine-readable form of this table;
tests/integration/test_ros_usage.py checks it against the parameters the nodes declare):
  num_generators  how many posture generator nodes are started (default 2: a child's motion is
                  planned on one while the other solves the next postures); launch-only
  scenario_dirs   comma-separated scenario directories: the `scenario_dirs` parameter of every
                  node (default: empty = the params files' value)
  recording_dir   where the planner writes its MCAP bags: its `recording_dir` parameter
                  (default: empty = the params file's value)
  log_level       `--ros-args --log-level` of every node (debug, info, warn, error, fatal;
                  default info); a ROS argument, not a parameter
  config_dir      the directory whose params/posture_generator.yaml and params/contact_planner.yaml
                  give every other parameter (default: $CONTACT_PLANNING_ROOT/config, else the
                  repository this file belongs to); launch-only
Every other parameter comes from the params files: edit them, or pass config_dir:=<your copy>.

Run it in the shell of `source env.sh` (which sources ros2_ws/install/local_setup.bash: the
console scripts need it). Without `ros2 launch` (no launch_ros, e.g. the PyPI wheels), the same
processes (what scripts/run_nodes.sh starts; tests/support/launch_file.py reads this file's
process list as launch does), here with one generator:
    source env.sh
    ros2_ws/install/lib/posture_generator/posture_generator_node --ros-args \
        --params-file config/params/posture_generator.yaml &
    ros2_ws/install/lib/contact_planner/contact_planner_node --ros-args \
        --params-file config/params/contact_planner.yaml
"""
import os
from pathlib import Path

import yaml
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


# Launch argument -> (the nodes whose parameter it sets, the parameter); None: it sets no
# parameter. A literal, so that a test can read it without launch installed. An argument that
# sets a parameter defaults to "" (= the params file's value).
ARGUMENTS = {
    "num_generators": None,  # the number of posture_generator nodes
    "scenario_dirs": (("posture_generator", "contact_planner"), "scenario_dirs"),
    "recording_dir": (("contact_planner",), "recording_dir"),
    "log_level": None,       # --ros-args --log-level of every node
    "config_dir": None,      # where params/<node>.yaml are read from
}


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


def _directories(text: str) -> list:
    """A comma-separated list of directories, made absolute (empty: [])."""
    return [os.path.abspath(d.strip()) for d in text.split(",") if d.strip()]


def _nodes(context, *args, **kwargs):
    count = int(LaunchConfiguration("num_generators").perform(context))
    if count < 1:
        raise ValueError("num_generators must be at least 1")
    config_dir = LaunchConfiguration("config_dir").perform(context)
    log_level = LaunchConfiguration("log_level").perform(context)

    params = {node: _parameters(config_dir, node)
              for node in ("posture_generator", "contact_planner")}
    for argument, target in ARGUMENTS.items():  # arguments that set parameters, when given
        if target is None:
            continue
        nodes, parameter = target
        text = LaunchConfiguration(argument).perform(context).strip()
        if not text:
            continue
        # `*_dirs`: a comma-separated list of directories; any other: one path
        value = _directories(text) if parameter.endswith("_dirs") else os.path.abspath(text)
        for node in nodes:
            params[node][parameter] = value

    names = ["posture_generator"] + [f"posture_generator_{i}" for i in range(2, count + 1)]
    actions = [Node(package="posture_generator", executable="posture_generator_node", name=name,
                    parameters=[params["posture_generator"]],
                    ros_arguments=["--log-level", log_level], output="screen", emulate_tty=True)
               for name in names]
    actions.append(Node(package="contact_planner", executable="contact_planner_node",
                        name="contact_planner", parameters=[params["contact_planner"]],
                        ros_arguments=["--log-level", log_level], output="screen",
                        emulate_tty=True))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("num_generators", default_value="2",
                              description="Number of posture generator nodes."),
        DeclareLaunchArgument("scenario_dirs", default_value="",
                              description="Comma-separated scenario directories (the nodes' "
                                          "scenario_dirs parameter); empty: the params files'."),
        DeclareLaunchArgument("recording_dir", default_value="",
                              description="Directory of the planner's MCAP bags (its "
                                          "recording_dir parameter); empty: the params file's."),
        DeclareLaunchArgument("log_level", default_value="info",
                              description="Log level of every node."),
        DeclareLaunchArgument("config_dir", default_value=_default_config_dir(),
                              description="Directory holding params/posture_generator.yaml and "
                                          "params/contact_planner.yaml."),
        OpaqueFunction(function=_nodes),
    ])
