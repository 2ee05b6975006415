"""What a plan sends out: topics while it plans and at its end, and the MCAP bag of the request.

The node publishes, for each planning request, its events and plan (JSON), every posture result
it receives (JSON), each solved posture as markers and joint states, and at the plan's end its
motions (trajectories and the free bodies' paths); a `PlanSession` does
both the publishing and the recording, so the bag holds exactly what was published, with the
same time stamps (per topic in the same order; across topics, drawings may come later than the
text they draw, see PlanSession). The plan comes last, once its bag is finished.

Recording faults never stop a plan: a bag that cannot be created, or whose writing fails (a
full disk, a directory made read-only), is removed, and the plan's ``recording`` says why
(``{"path": null, "error": ...}``); everything is still published.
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
from .recording import PlanRecorder, check_directory, is_finished, topics
from .recording.topics import rclpy_qos
from .visualization import PostureVisualizer

CLOSE_TIMEOUT_S = 30.0   # a session's threads have this long to drain at shutdown
PLAN_SENT_TIMEOUT_S = 30.0  # the plan's answer waits this long for the plan to be sent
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
        if self.record:
            self.check_recording_dir()

    def check_recording_dir(self):
        """Say at start-up what a plan would otherwise find out: that recording_dir cannot
        hold bags, or holds bags a killed planner left unfinished."""
        log = self.node.get_logger()
        why = check_directory(self.recording_dir)
        if why is not None:
            log.warning(f"recording_dir {self.recording_dir} {why}: plans will be answered "
                        "without a bag, their recording.error saying why (set the parameter "
                        "recording_dir to a writable directory, or record to false)")
            return
        unfinished = [p.name for p in sorted(self.recording_dir.glob("*.mcap"))
                      if not is_finished(p)]
        if unfinished:
            log.warning(f"recording_dir {self.recording_dir} holds {len(unfinished)} bag(s) "
                        f"never finished (a planner killed while planning), e.g. "
                        f"{unfinished[0]}: `python -m contact_planner.recording.recover <bag>` "
                        "writes a finished copy")

    def open(self, request_id: str) -> "PlanSession":
        session = PlanSession(self, request_id)
        with self._lock:
            self._sessions.add(session)
        return session

    def forget(self, session: "PlanSession"):
        with self._lock:
            self._sessions.discard(session)

    def close_all(self, timeout: float = CLOSE_TIMEOUT_S):
        """Finish every open bag (shutdown: SIGINT / SIGTERM)."""
        with self._lock:
            sessions = list(self._sessions)
        for session in sessions:
            session.close()
        for session in sessions:
            session.wait_closed(timeout)


class PlanSession:
    """Publishes and records the output of one planning request.

    The search hands its output over and goes on: two threads of the session's own publish and
    record it, in the order given. The *sender* takes the text (events, posture results: cheap,
    so that listeners get each step at once); the *drawer* takes the drawings of solved
    postures (markers and joint states, tens of milliseconds each), which the sender hands it.
    The plan goes last: when the text before it is out, the drawer draws the plan's postures,
    sends its motions, records the plan, finishes the bag, then publishes the plan with a ``recording`` that says
    how the bag ended; :meth:`plan` returns then, so the planner answers with a finished bag
    (or the reason there is none).
    """

    def __init__(self, outputs: PlanOutputs, request_id: str):
        self.outputs = outputs
        self.request_id = request_id
        self.recorder = None
        self.recording_error = None  # why the request has no bag
        self._failure = threading.Lock()
        if outputs.record:
            try:
                self.recorder = PlanRecorder(outputs.recording_dir, request_id or "plan")
            except OSError as exc:
                self._recording_failed(f"cannot create a bag in recording_dir "
                                       f"{outputs.recording_dir}: {type(exc).__name__}: {exc}")
        self._solved = 0
        self._drawings = {}   # id(result) -> (result, (markers, joint states)), newest last
        self._outbox = queue.SimpleQueue()   # for the sender: text
        self._drawbox = queue.SimpleQueue()  # for the drawer: drawings
        self._plan_sent = queue.SimpleQueue()
        self._sender = threading.Thread(target=self._send_all, args=(self._outbox,),
                                        name=f"plan-output-{request_id}", daemon=True)
        self._drawer = threading.Thread(target=self._send_all, args=(self._drawbox,),
                                        name=f"plan-drawing-{request_id}", daemon=True)
        self._sender.start()
        self._drawer.start()
        self._closed = False

    @property
    def path(self):
        recorder = self.recorder
        return str(recorder.path) if recorder is not None else None

    def recording(self):
        """The plan's ``recording``: None (recording off), {"path"}, or {"path": None,
        "error"} when the bag could not be written."""
        if not self.outputs.record:
            return None
        if self.recording_error is not None:
            return {"path": None, "error": self.recording_error}
        return {"path": self.path}

    # --- what the plan produces (called by the search; queued for the sender thread) -----------
    # The JSON text is made here, in the caller's thread: a message says what the dict held
    # when it was handed over, and a value JSON cannot hold fails the caller as it did.
    def event(self, event: dict):
        self._outbox.put((self._event, (event.get("kind"), json.dumps(event, allow_nan=False))))

    def results(self, results):
        """Posture results as they arrive from the generators; solved ones are also drawn."""
        texts = [json.dumps(result, allow_nan=False) for result in results]
        self._outbox.put((self._results, list(zip(results, texts))))

    def plan(self, plan: dict, timeout: float = PLAN_SENT_TIMEOUT_S) -> dict:
        """Send the final plan, after each of its postures drawn in order (the last one stays)
        and the bag finished. Returns the plan as sent, its ``recording`` filled in (or after
        `timeout`: the plan as given)."""
        json.dumps(plan, allow_nan=False)  # a value JSON cannot hold fails the caller
        self._outbox.put((self._drawbox.put, (self._plan, plan)))  # after the text before it
        try:
            return self._plan_sent.get(timeout=timeout)
        except queue.Empty:
            self.outputs.node.get_logger().error(
                f"plan {self.request_id}: not sent within {timeout:g} s; answering it anyway")
            plan["recording"] = self.recording()
            return plan

    def close(self):
        """Let the threads send what is queued, then finish the bag (if :meth:`plan` has not);
        returns at once (once; shutdown may call it again)."""
        if not self._closed:
            self._closed = True
            self._outbox.put(None)  # the sender then closes the drawer's queue

    def wait_closed(self, timeout: float = CLOSE_TIMEOUT_S) -> bool:
        """Wait until everything is sent and the bag finished (shutdown); False on timeout
        (the bag is then finished as it is)."""
        self.close()
        self._sender.join(timeout)
        self._drawer.join(timeout)
        if self._drawer.is_alive():
            self.outputs.node.get_logger().error(
                f"plan output still sending after {timeout:g} s; closing the bag")
            self._finish_bag()
        return not self._drawer.is_alive()

    # --- the sender and drawer threads ---------------------------------------------------------
    def _send_all(self, box):
        while True:
            task = box.get()
            if task is None:
                break
            handler, item = task
            try:
                handler(item)
            except Exception as exc:  # output must never stop the plan, nor this thread
                self.outputs.node.get_logger().error(f"plan output failed: {exc!r}")
        if box is self._outbox:
            self._drawbox.put(None)
        else:
            self._finish_bag()
            self.outputs.forget(self)

    def _event(self, item):
        kind, text = item
        self._send("events", _string(text))
        if kind in ("child_solved", "motion_planned", "node_expanded", "finished"):
            self._flush()  # one chunk per search step: a crash loses at most one step

    def _results(self, results):
        for result, text in results:
            self._send("posture_results", _string(text))
            if result.get("status") == "solved":
                self._solved += 1
                caption = f"solved {{{','.join(result.get('contact_ids', []))}}}"
                self._drawbox.put((self._draw, (result, caption)))

    def _plan(self, plan):
        """(drawer) The plan's postures drawn and its motions sent, the plan recorded, the bag
        finished, then the plan published with a ``recording`` that says how that went: the
        bag, when it exists, holds what subscribers got."""
        try:
            for index, posture in enumerate(plan.get("postures", []), start=1):
                caption = (f"{index}: {{{','.join(posture['contacts'])}}} "
                           f"{posture.get('transition') or 'start'}")
                self._draw((posture["result"], caption))
            self._motions(plan)
            plan["recording"] = self.recording()
            data = serialize_message(_string(json.dumps(plan, allow_nan=False)))
            self._record("plan", data, self.outputs.node.get_clock().now().nanoseconds)
            self._finish_bag()
            if plan["recording"] != self.recording():  # the bag failed meanwhile
                plan["recording"] = self.recording()
                data = serialize_message(_string(json.dumps(plan, allow_nan=False)))
            self._publish("plan", data)
        finally:
            self._plan_sent.put(plan)  # the answer never waits for a failed send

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
    def _draw(self, item):
        result, caption = item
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
        time_ns = self.outputs.node.get_clock().now().nanoseconds
        # Serialised once, for the publisher and the bag alike: converting a posture's marker
        # array to CDR takes about 9 ms, and publishing the message object would do it again.
        data = serialize_message(msg)
        self._publish(stream, data)
        self._record(stream, data, time_ns)

    def _publish(self, stream: str, data: bytes):
        try:
            self.outputs.publishers[stream].publish(data)
        except Exception:  # the context is shutting down; the bag still gets the message
            pass

    def _record(self, stream: str, data: bytes, time_ns: int):
        recorder = self.recorder
        if recorder is None or recorder.closed:
            return
        _cls, type_name, qos = STREAMS[stream]
        try:
            recorder.record(self.outputs.publishers[stream].topic_name, type_name, data, qos,
                            time_ns)
        except ValueError:  # closed meanwhile (shutdown)
            pass
        except OSError as exc:
            self._write_failed(recorder, exc)

    def _flush(self):
        recorder = self.recorder
        if recorder is not None:
            try:
                recorder.flush()
            except OSError as exc:
                self._write_failed(recorder, exc)

    def _finish_bag(self):
        recorder = self.recorder
        if recorder is None:
            return
        try:
            recorder.close()
        except OSError as exc:
            self._write_failed(recorder, exc)

    def _write_failed(self, recorder, exc):
        self._recording_failed(f"writing {recorder.path} failed: {type(exc).__name__}: {exc}; "
                               "the unfinished bag was removed", recorder)

    def _recording_failed(self, why, recorder=None):
        """No bag for this request: say why (once), remove what was written."""
        with self._failure:
            if self.recording_error is not None:
                return
            self.recording_error = why
            self.recorder = None
        if recorder is not None:
            recorder.discard()
        self.outputs.node.get_logger().warning(f"plan {self.request_id}: not recorded: {why}")


class RecordingSolver:
    """A PostureSolver that hands every batch of results to the session as it arrives."""

    def __init__(self, solver, session: PlanSession):
        self._solver, self._session = solver, session

    def solve_many(self, requests, **options):   # (options: abandon_if, solver_interface)
        results = self._solver.solve_many(requests, **options)
        self._session.results([r for r in results if r is not None])   # (None: abandoned)
        return results

    def __getattr__(self, name):  # refusals, statistics... of the wrapped solver
        return getattr(self._solver, name)


def _string(text: str) -> String:
    msg = String()
    msg.data = text
    return msg
