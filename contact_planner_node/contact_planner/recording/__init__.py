"""MCAP recording of a planning request in the form rosbag2 (Jazzy) and Foxglove read.

Writing (the node)::

    from contact_planner.recording import PlanRecorder, topics
    recorder = PlanRecorder(directory, request_id)          # opens <id>_<UTC time>.mcap
    try:
        recorder.record(topics.EVENTS, topics.STRING, string_msg, EVENTS_QOS, time_ns)
        ...
        recorder.flush()                                      # e.g. after each search step
    finally:
        recorder.close()                                      # idempotent; returns the path

Reading: :func:`load_plan`, :func:`load_postures`, :func:`iter_messages` (no rclpy needed).
A bag that was never finished (a killed planner): :func:`recover` writes a finished copy
(``recover_bag <file>``).
"""
from . import topics
from .definitions import full_definition, type_hash
from .qos import parse_qos_yaml, qos_profile_yaml
from .reader import (BagMessage, channels, iter_messages, load_plan, load_plan_file,
                     load_posture_results, load_postures)
from .recover import recover
from .writer import (PlanRecorder, bag_file_name, check_directory, is_finished,
                     sanitize_request_id)

__all__ = ["PlanRecorder", "bag_file_name", "sanitize_request_id", "topics", "full_definition",
           "type_hash", "qos_profile_yaml", "parse_qos_yaml", "BagMessage", "channels",
           "iter_messages", "load_plan", "load_plan_file", "load_postures",
           "load_posture_results", "recover", "check_directory", "is_finished"]
