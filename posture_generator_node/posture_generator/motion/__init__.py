"""Motions between postures: quasi-static, collision-free paths that keep the held contacts.

Plain Python (Pinocchio, coal, scipy's HiGHS, OMPL), no ROS. Entry point:

    from posture_generator.motion import MotionPlanner, PostureState
    planner = MotionPlanner(system)                       # one per System, reused
    motion = planner.plan(PostureState.from_result(system, parent_result),
                          PostureState.from_result(system, child_result), options)

``motion`` is the JSON of docs/contracts.md ("Motions"): status ``found`` or ``not_found``, the
method (``direct`` or ``sampling``), one ``trajectory_msgs/JointTrajectory``-shaped trajectory
per robot, the free bodies' poses, the contact forces and the checks' figures per waypoint.
"""
from .options import MotionOptions
from .planner import MotionPlanner, MotionError
from .state import PostureState

__all__ = ["MotionError", "MotionOptions", "MotionPlanner", "PostureState"]
