"""Test helper (run as a process): subscribe to the planner's topics and write what arrives.

    python live_subscriber.py OUT.jsonl EXPECTED_COUNT TIMEOUT_S [TOPIC ...]

Raw subscriptions (the CDR bytes as received), reliable, volatile, depth 1000 (compatible with
every publisher QoS the planner uses). Prints READY once subscribed; writes one JSON line per
message received ({"topic", "type", "data": hex}) in arrival order when EXPECTED_COUNT messages
arrived (plus 0.5 s for any extra one) or TIMEOUT_S passed; exit 0.
"""
import json
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from contact_planner.recording import topics
from contact_planner.replay import message_class


def main():
    out, expected, timeout = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
    wanted = sys.argv[4:] or list(topics.TYPES)
    rclpy.init()
    node = rclpy.create_node("recording_test_subscriber")
    qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000,
                     reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
    received = []
    for topic in wanted:
        type_name = topics.TYPES[topic]
        node.create_subscription(
            message_class(type_name), topic,
            lambda data, t=topic, ty=type_name: received.append(
                {"topic": t, "type": ty, "data": bytes(data).hex()}),
            qos, raw=True)
    print("READY", flush=True)
    deadline = time.monotonic() + timeout
    done_at = None
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if len(received) >= expected and done_at is None:
            done_at = time.monotonic()
        if done_at is not None and time.monotonic() - done_at > 0.5:
            break
    with open(out, "w", encoding="utf-8") as stream:
        for item in received:
            stream.write(json.dumps(item) + "\n")
    print("RECEIVED", len(received), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


if __name__ == "__main__":
    main()
