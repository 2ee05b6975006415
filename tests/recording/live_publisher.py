"""Test helper (run as a process): publish a planning run as the planner node does, recording it.

    python live_publisher.py BAG_DIR SPACING_S

Publishes recording_helpers.sample_messages(sample plan) on the planner's topics with their QoS
(after a subscriber is matched on every topic, 20 s at most), SPACING_S apart, and records each
message with PlanRecorder.record(topic, type, msg, qos, time.time_ns()) right after publishing
it, flushing at the end of each search step and closing at the end (finally). Prints
"BAG <path>".
"""
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import rclpy  # noqa: E402
from rclpy.duration import Duration  # noqa: E402
from recording_helpers import load_sample_plan, sample_messages  # noqa: E402

from contact_planner.recording import PlanRecorder, topics  # noqa: E402


def main():
    directory, spacing = sys.argv[1], float(sys.argv[2])
    rclpy.init()
    node = rclpy.create_node("recording_test_publisher")
    publishers = {topic: node.create_publisher(
        __import__("contact_planner.replay", fromlist=["message_class"]).message_class(type_name),
        topic, topics.rclpy_qos(topics.QOS[topic])) for topic, type_name in topics.TYPES.items()}
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and not all(
            p.get_subscription_count() >= 1 for p in publishers.values()):
        time.sleep(0.02)
    recorder = PlanRecorder(directory, "live run")
    try:
        for item in sample_messages(load_sample_plan(), "live run"):
            if item is None:
                recorder.flush()
                continue
            topic, type_name, msg, qos = item
            publishers[topic].publish(msg)
            recorder.record(topic, type_name, msg, qos, time.time_ns())
            time.sleep(spacing)
        for publisher in publishers.values():
            publisher.wait_for_all_acked(Duration(seconds=5))
    finally:
        recorder.close()
    print("BAG", recorder.path, flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
