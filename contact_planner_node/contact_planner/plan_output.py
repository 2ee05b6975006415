"""What a plan sends out: topics while it plans and at its end, and the MCAP bag of the request.

The node publishes, for each planning request, its events and plan (JSON), every posture result
it receives (JSON), and each solved posture as markers and joint states; a `PlanSession` does
both the publishing and the recording, so the bag holds exactly what was published, in order,
with the same time stamps.
"""
from __future__ import annotations

import json
import queue
import threading
from pathlib import Path

from rclpy.serialization import serialize_message
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from . import motion_output

from .recording import PlanRecorder, topics
from .recording.topics import rclpy_qos
from .visualization import PostureVisualizer

CLOSE_TIMEOUT_S = 30.0   # a session's sender has this long to drain when its plan ends
DRAWINGS_KEPT = 64       # drawings of solved postures kept for the plan's end to reuse

# publisher name (private to the node) -> (message class, type name, QoS)
STREAMS = {
    "events": (String, topics.STRING, topics.EVENTS_QOS),
    "plan": (String, topics.STRING, topics.PLAN_QOS),
    "posture_results": (String, topics.STRING, topics.POSTURE_RESULTS_QOS),
    # deeper than the module's defaults: the end of a plan draws all its postures at once
    "markers": (MarkerArray, topics.MARKER_ARRAY, dict(topics.MARKERS_QOS, depth=100)),
    "joint_states": (JointState, topics.JOINT_STATE, dict(topics.JOINT_STATES_QOS, depth=100)),
    # the plan's motions, at its end: a JointTrajectory per robot and transition, and the free
    # bodies' paths as markers (motion_output.py)
    "trajectories": (JointTrajectory, topics.JOINT_TRAJECTORY, topics.TRAJECTORIES_QOS),
    "motion_markers": (MarkerArray, topics.MARKER_ARRAY, topics.MOTION_MARKERS_QOS),
}


class PlanOutputs:
    """The node's publishers of plan output, and the sessions (one per running request)."""

    def __init__(self, node, model_dirs, record: bool, recording_dir):
        self.node = node
        self.record = bool(record)
        self.recording_dir = Path(recording_dir)
        self.visualizer = PostureVisualizer(model_dirs)
        self.publishers = {name: node.create_publisher(cls, f"~/{name}", rclpy_qos(qos))
                           for name, (cls, _type, qos) in STREAMS.items()}
        self._sessions: set[PlanSession] = set()
        self._lock = threading.Lock()

    def open(self, request_id: str) -> "PlanSession":
        session = PlanSession(self, request_id)
        with self._lock:
            self._sessions.add(session)
        return session

    def forget(self, session: "PlanSession"):
        with self._lock:
            self._sessions.discard(session)

    def close_all(self):
        """Finish every open bag (shutdown: SIGINT / SIGTERM)."""
        with self._lock:
            sessions = list(self._sessions)
        for session in sessions:
            session.close()


class PlanSession:
    """Publishes and records the output of one planning request.

    The search hands its output over and goes on: one thread of the session's own serialises,
    draws, publishes and records it, in the order given. Drawing and recording a solved posture
    takes tens of milliseconds, which the next posture solve need not wait for. `close` returns
    once everything handed over is published and the bag is finished.
    """

    def __init__(self, outputs: PlanOutputs, request_id: str):
        self.outputs = outputs
        self.recorder = None
        if outputs.record:
            self.recorder = PlanRecorder(outputs.recording_dir, request_id or "plan")
        self._solved = 0
        self._drawings = {}   # id(result) -> (result, (markers, joint states)), newest last
        self._outbox = queue.SimpleQueue()
        self._sender = threading.Thread(target=self._send_all, name=f"plan-output-{request_id}",
                                        daemon=True)
        self._sender.start()
        self._closed = False

    @property
    def path(self):
        return str(self.recorder.path) if self.recorder is not None else None

    # --- what the plan produces (called by the search; queued for the sender thread) -----------
    # The JSON text is made here, in the caller's thread: a message says what the dict held
    # when it was handed over, and a value JSON cannot hold fails the caller as it did.
    def event(self, event: dict):
        self._outbox.put((self._event, (event.get("kind"), json.dumps(event, allow_nan=False))))

    def results(self, results):
        """Posture results as they arrive from the generators; solved ones are also drawn."""
        texts = [json.dumps(result, allow_nan=False) for result in results]
        self._outbox.put((self._results, list(zip(results, texts))))

    def plan(self, plan: dict):
        """The final plan, then each of its postures drawn in order (the last one stays)."""
        self._outbox.put((self._plan, (plan, json.dumps(plan, allow_nan=False))))

    def close(self):
        """Send what is queued, then finish the bag (once; shutdown may call it again)."""
        if not self._closed:
            self._closed = True
            self._outbox.put(None)
            self._sender.join(timeout=CLOSE_TIMEOUT_S)
            if self._sender.is_alive():
                self.outputs.node.get_logger().error(
                    f"plan output still sending after {CLOSE_TIMEOUT_S} s; closing the bag")
        if self.recorder is not None:
            self.recorder.close()
        self.outputs.forget(self)

    # --- the sender thread ---------------------------------------------------------------------
    def _send_all(self):
        while True:
            task = self._outbox.get()
            if task is None:
                return
            handler, item = task
            try:
                handler(item)
            except Exception as exc:  # output must never stop the plan, nor this thread
                self.outputs.node.get_logger().error(f"plan output failed: {exc!r}")

    def _event(self, item):
        kind, text = item
        self._send("events", _string(text))
        if kind in ("child_solved", "node_expanded", "finished") and self.recorder:
            self.recorder.flush()  # one chunk per search step: a crash loses at most one step

    def _results(self, results):
        for result, text in results:
            self._send("posture_results", _string(text))
            if result.get("status") == "solved":
                self._solved += 1
                self._draw(result, f"solved {{{','.join(result.get('contact_ids', []))}}}")

    def _plan(self, item):
        plan, text = item
        self._send("plan", _string(text))
        for index, posture in enumerate(plan.get("postures", []), start=1):
            self._draw(posture["result"],
                       f"{index}: {{{','.join(posture['contacts'])}}} {posture.get('transition') or 'start'}")
        self._motions(plan)

    def _motions(self, plan):
        """Each transition's trajectories (one per robot) and the free bodies' paths."""
        try:
            trajectories = motion_output.joint_trajectories(plan)
            markers = motion_output.object_path_markers(
                plan, stamp=self.outputs.node.get_clock().now().to_msg())
        except Exception as exc:  # a malformed motion must not stop the plan's output
            self.outputs.node.get_logger().warning(f"cannot publish the plan's motions: {exc!r}")
            return
        for message in trajectories:
            self._send("trajectories", message)
        if trajectories:
            self._send("motion_markers", markers)

    # --- plumbing ------------------------------------------------------------------------------
    def _draw(self, result, caption):
        node, visualizer = self.outputs.node, self.outputs.visualizer
        stamp = node.get_clock().now()
        try:
            drawing = self._redrawn(result, stamp, caption)
            if drawing is None:
                drawing = (visualizer.marker_array(result, stamp=stamp.to_msg(), caption=caption),
                           visualizer.joint_states(result, stamp=stamp.to_msg()))
                self._keep_drawing(result, drawing)
        except Exception as exc:  # a model that cannot be drawn must not stop the plan
            node.get_logger().warning(f"cannot draw posture {caption}: {exc!r}")
            return
        markers, states = drawing
        self._send("markers", markers)
        for state in states:
            self._send("joint_states", state)

    def _redrawn(self, result, stamp, caption):
        """The drawing of a result drawn earlier in this plan (the plan's postures at its end
        were drawn when solved), restamped and recaptioned; None if it was not kept."""
        kept = self._drawings.get(id(result))
        if kept is None:
            return None
        return self.outputs.visualizer.restamped(*kept[1], stamp=stamp.to_msg(), caption=caption)

    def _keep_drawing(self, result, drawing):
        # The result itself is kept with its drawing, so that its id is not reused meanwhile.
        self._drawings[id(result)] = (result, drawing)
        if len(self._drawings) > DRAWINGS_KEPT:
            del self._drawings[next(iter(self._drawings))]   # the oldest

    def _send(self, stream: str, msg):
        publisher = self.outputs.publishers[stream]
        time_ns = self.outputs.node.get_clock().now().nanoseconds
        # Serialised once, for the publisher and the bag alike: converting a posture's marker
        # array to CDR takes about 9 ms, and publishing the message object would do it again.
        data = serialize_message(msg)
        try:
            publisher.publish(data)
        except Exception:  # the context is shutting down; the bag still gets the message
            pass
        if self.recorder is not None and not self.recorder.closed:
            _cls, type_name, qos = STREAMS[stream]
            try:
                self.recorder.record(publisher.topic_name, type_name, data, qos, time_ns)
            except ValueError:  # closed meanwhile (shutdown)
                pass


class RecordingSolver:
    """A PostureSolver that hands every batch of results to the session as it arrives."""

    def __init__(self, solver, session: PlanSession):
        self._solver, self._session = solver, session

    def solve_many(self, requests):
        results = self._solver.solve_many(requests)
        self._session.results(results)
        return results

    def __getattr__(self, name):  # refusals, statistics... of the wrapped solver
        return getattr(self._solver, name)


def _string(text: str) -> String:
    msg = String()
    msg.data = text
    return msg
