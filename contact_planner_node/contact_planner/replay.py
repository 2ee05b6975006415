"""Publish a recorded MCAP bag back onto its topics, for machines without rosbag2.

``replay <bag.mcap> [--rate R] [--loop] [--topics T ...] [--wait-for-subscribers S]``

Every message is published, as its recorded CDR bytes, on its recorded topic with the recorded
type, in recording order, with the recorded time between messages divided by ``--rate``. Each
topic's publisher gets the QoS the bag recorded (``offered_qos_profiles``: history and depth,
reliability, durability). ``--wait-for-subscribers S`` waits up to S seconds, before the first
message, until every topic has a subscriber (it goes on after S with whatever is matched).
At the end the reliable publishers are given up to ``--ack-timeout`` seconds to have every
message acknowledged, then the program exits 0; with ``--loop`` it starts again. SIGINT or
SIGTERM stops it cleanly (exit 0).

Motions: when the bag's plan carries motions (docs/contracts.md, "Motions"), each is then
played in time, after the recorded messages: the robots' joint states and the scene's markers
(on /contact_planner/joint_states and /contact_planner/markers) move along every transition's
trajectory at ``--motion-fps`` frames per second of motion time, divided by ``--rate``.
``--no-motions`` leaves them out.
"""
from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
import time

__all__ = ["main", "load_bag", "message_class"]


def message_class(type_name: str):
    """The rclpy message class of ``pkg/msg/Type``."""
    package, namespace, name = type_name.split("/")
    module = importlib.import_module(f"{package}.{namespace}")
    return getattr(module, name)


def load_bag(path, topics=None):
    """(channels, messages) of a bag: channels = {topic: (type, QosSpec)}, messages =
    [(topic, log_time_ns, cdr bytes)] in file order."""
    from .recording.qos import QosSpec, parse_qos_yaml
    from .recording.reader import channels as read_channels
    from .recording.reader import iter_messages

    wanted = set(topics) if topics else None
    info = read_channels(path)
    chans = {}
    for topic, channel in info.items():
        if wanted is not None and topic not in wanted:
            continue
        profiles = parse_qos_yaml(channel.offered_qos_profiles)
        chans[topic] = (channel.type, profiles[0] if profiles else QosSpec())
    messages = [(m.topic, m.log_time_ns, m.data)
                for m in iter_messages(path, list(chans) if chans else None, decode=False)
                if m.topic in chans]
    return chans, messages


def _parse_args(argv):
    parser = argparse.ArgumentParser(
        prog="replay", description="Publish a recorded MCAP bag back onto its topics.")
    parser.add_argument("bag", help="the .mcap file")
    parser.add_argument("--rate", type=float, default=1.0,
                        help="time factor (2 = twice as fast; default 1)")
    parser.add_argument("--loop", action="store_true", help="start again at the end")
    parser.add_argument("--topics", nargs="+", metavar="T", help="replay only these topics")
    parser.add_argument("--wait-for-subscribers", type=float, default=0.0, metavar="S",
                        help="wait up to S seconds for a subscriber on every topic first")
    parser.add_argument("--ack-timeout", type=float, default=5.0, metavar="S",
                        help="at the end, wait up to S s for reliable deliveries (default 5)")
    parser.add_argument("--node-name", default="contact_planner_replay")
    parser.add_argument("--no-motions", action="store_true",
                        help="do not play the plan's motions after the recorded messages")
    parser.add_argument("--motion-fps", type=float, default=20.0,
                        help="frames per second of motion time when playing motions (default 20)")
    parser.add_argument("--model-dir", action="append", dest="model_dirs",
                        help="model directory for drawing the motions (default: the "
                             "repository's config/)")
    args, ros_args = parser.parse_known_args(argv)
    if args.rate <= 0:
        parser.error("--rate must be > 0")
    return args, ros_args


def main(argv=None) -> int:
    args, ros_args = _parse_args(sys.argv[1:] if argv is None else argv)
    try:
        channels, messages = load_bag(args.bag, args.topics)
    except (OSError, ValueError) as exc:
        print(f"replay: cannot read {args.bag}: {exc}", file=sys.stderr)
        return 2
    if args.topics:
        missing = sorted(set(args.topics) - set(channels))
        if missing:
            print(f"replay: not in the bag: {', '.join(missing)}", file=sys.stderr)
    plan = None
    if not args.no_motions:
        from .motion_output import transitions
        from .recording.reader import load_plan
        try:
            plan = load_plan(args.bag)
        except (OSError, ValueError, LookupError):
            plan = None
        if plan is not None and not transitions(plan):
            plan = None
    if not messages and plan is None:
        print("replay: nothing to publish", file=sys.stderr)
        return 1

    import rclpy
    from rclpy.duration import Duration
    from rclpy.signals import SignalHandlerOptions

    from .recording.topics import rclpy_qos

    stop = threading.Event()

    def on_signal(signum, frame):  # noqa: ARG001
        stop.set()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    rclpy.init(args=["--ros-args", *ros_args] if ros_args else None,
               signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node(args.node_name)
    published = 0
    try:
        publishers = {}
        reliable = []
        for topic, (type_name, spec) in list(channels.items()):
            try:
                msg_class = message_class(type_name)
            except (ImportError, AttributeError, ValueError):
                print(f"replay: skipping {topic}: message type {type_name} is not installed "
                      "here", file=sys.stderr)
                del channels[topic]
                continue
            publisher = node.create_publisher(msg_class, topic, rclpy_qos(spec))
            publishers[topic] = publisher
            if spec.reliability == "reliable":
                reliable.append(publisher)
        if args.wait_for_subscribers > 0:
            deadline = time.monotonic() + args.wait_for_subscribers
            while not stop.is_set() and time.monotonic() < deadline:
                if all(p.get_subscription_count() >= 1 for p in publishers.values()):
                    break
                stop.wait(0.02)
        while not stop.is_set():
            start_wall = time.monotonic()
            first_time = messages[0][1]
            for topic, log_time, data in messages:
                if topic not in publishers:
                    continue
                due = start_wall + (log_time - first_time) / 1e9 / args.rate
                delay = due - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    break
                publishers[topic].publish(data)
                published += 1
            if plan is not None and not stop.is_set():
                published += _play_motions(node, publishers, plan, args, stop)
            if not args.loop:
                break
        if not stop.is_set():
            for publisher in reliable:
                publisher.wait_for_all_acked(Duration(seconds=args.ack_timeout))
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    print(f"replay: published {published} messages on {len(channels)} topics")
    return 0


def _play_motions(node, publishers, plan, args, stop) -> int:
    """Publish joint states and markers along every motion of the plan, in (scaled) time."""
    from sensor_msgs.msg import JointState
    from visualization_msgs.msg import MarkerArray

    from .motion_output import frames
    from .recording import topics
    from .recording.topics import rclpy_qos
    from .visualization import PostureVisualizer

    for topic, cls, qos in ((topics.MARKERS, MarkerArray, topics.MARKERS_QOS),
                            (topics.JOINT_STATES, JointState, topics.JOINT_STATES_QOS)):
        if topic not in publishers:
            publishers[topic] = node.create_publisher(cls, topic, rclpy_qos(qos))
    visualizer = PostureVisualizer(args.model_dirs)
    sent, clock_start, last_k = 0, time.monotonic(), None
    offset = 0.0
    for k, t, result, caption in frames(plan, args.motion_fps):
        if k != last_k:   # the next motion starts after the previous one's end
            offset = 0.0 if last_k is None else offset_end
            last_k = k
        offset_end = offset + t
        delay = clock_start + offset_end / args.rate - time.monotonic()
        if delay > 0 and stop.wait(delay):
            break
        stamp = node.get_clock().now().to_msg()
        publishers[topics.MARKERS].publish(visualizer.marker_array(result, stamp=stamp,
                                                                   caption=caption))
        for state in visualizer.joint_states(result, stamp=stamp):
            publishers[topics.JOINT_STATES].publish(state)
        sent += 1
    return sent


if __name__ == "__main__":
    sys.exit(main())
