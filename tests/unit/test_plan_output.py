"""PlanSession: the search hands output over; the session's sender thread publishes it in order,
and close() returns only once all of it is out (the bag's completeness rests on that)."""

import json
import threading
import time
from types import SimpleNamespace

from rclpy.serialization import deserialize_message
from builtin_interfaces.msg import Time
from std_msgs.msg import String
from visualization_msgs.msg import Marker, MarkerArray

from contact_planner.plan_output import PlanSession
from contact_planner.visualization import PostureVisualizer


class FakePublisher:
    def __init__(self, name, log):
        self.topic_name, self._log = f"/contact_planner/{name}", log

    def publish(self, msg):
        self._log.append((self.topic_name, msg))


class GatedVisualizer:
    """Draws like the real one (a marker array per posture), once its gate is open, and fails
    on demand."""

    def __init__(self):
        self.gate, self.drawn = threading.Event(), []
        self.gate.set()

    def marker_array(self, result, stamp, caption):
        self.gate.wait()
        if result.get("undrawable"):
            raise ValueError("no model")
        self.drawn.append(caption)
        markers = [Marker(ns="robot/collision"), Marker(ns="caption", text=caption)]
        for marker in markers:
            marker.header.stamp = stamp
        return MarkerArray(markers=markers)

    restamped = staticmethod(PostureVisualizer.restamped)

    def joint_states(self, result, stamp):
        return []


def _outputs():
    log = []
    def now():
        ns = time.time_ns()
        return SimpleNamespace(nanoseconds=ns, to_msg=lambda: Time(sec=ns // 10**9,
                                                                   nanosec=ns % 10**9))
    clock = SimpleNamespace(now=now)
    logger = SimpleNamespace(warning=lambda text: log.append(("warning", text)),
                             error=lambda text: log.append(("error", text)))
    node = SimpleNamespace(get_clock=lambda: clock, get_logger=lambda: logger)
    names = ("events", "plan", "posture_results", "markers", "joint_states")
    return SimpleNamespace(node=node, record=False, visualizer=GatedVisualizer(),
                           publishers={n: FakePublisher(n, log) for n in names},
                           forget=lambda session: None), log


def _topics(log):
    return [entry[0].rsplit("/", 1)[-1] for entry in log if entry[0].startswith("/")]


def test_output_keeps_the_order_it_was_handed_over_in_and_close_drains_it():
    outputs, log = _outputs()
    session = PlanSession(outputs, "r1")
    session.event({"kind": "child_solved", "n": 1})
    session.results([{"status": "solved", "contact_ids": ["C1"]}, {"status": "infeasible"}])
    session.event({"kind": "node_expanded", "n": 2})
    session.plan({"status": "goal_reached",
                  "postures": [{"contacts": ["C1"], "result": {"status": "solved"}}]})
    session.close()
    assert _topics(log) == ["events", "posture_results", "markers", "posture_results", "events",
                            "plan", "markers"]
    # what is published is the message's CDR, the bytes the bag records
    assert json.loads(deserialize_message(log[0][1], String).data) == {"kind": "child_solved", "n": 1}
    markers = [deserialize_message(data, MarkerArray) for topic, data in log
               if topic.endswith("/markers")]
    assert [m.markers[1].text for m in markers] == ["solved {C1}", "1: {C1} start"]


def test_the_search_does_not_wait_for_the_drawing():
    outputs, log = _outputs()
    outputs.visualizer.gate.clear()   # drawing blocks until the test opens the gate
    session = PlanSession(outputs, "r2")
    handed_over = threading.Event()

    def search():
        session.results([{"status": "solved", "contact_ids": ["C1"]}] * 3)
        handed_over.set()

    threading.Thread(target=search).start()
    assert handed_over.wait(timeout=10.0), "the hand-over waited for the drawing"
    assert "markers" not in _topics(log)
    outputs.visualizer.gate.set()
    session.close()
    assert _topics(log).count("markers") == 3


def test_a_failing_drawing_does_not_stop_what_follows():
    outputs, log = _outputs()
    session = PlanSession(outputs, "r3")
    session.results([{"status": "solved", "undrawable": True, "contact_ids": ["C1"]}])
    session.event({"kind": "finished"})
    session.close()
    assert _topics(log) == ["posture_results", "events"]
    assert any(entry[0] == "warning" and "cannot draw" in entry[1] for entry in log)


def test_a_value_json_cannot_hold_fails_the_caller():
    outputs, _log = _outputs()
    session = PlanSession(outputs, "r4")
    try:
        session.event({"kind": "child_solved", "metric": float("nan")})
    except ValueError:
        pass
    else:
        raise AssertionError("NaN in an event must fail where it is handed over")
    finally:
        session.close()


def test_close_twice_is_harmless():
    outputs, log = _outputs()
    session = PlanSession(outputs, "r5")
    session.event({"kind": "finished"})
    session.close()
    session.close()
    assert _topics(log) == ["events"]


def test_the_plan_at_its_end_reuses_the_drawings_of_its_postures():
    """The plan's postures were drawn when solved: at the end they are sent again restamped
    and recaptioned, not drawn anew; a posture not drawn before is drawn."""
    outputs, log = _outputs()
    session = PlanSession(outputs, "r6")
    first, second = {"status": "solved", "contact_ids": ["C1"]}, {"status": "solved"}
    session.results([first])
    session.plan({"status": "goal_reached",
                  "postures": [{"contacts": ["C1"], "result": first},
                               {"contacts": ["C1", "C2"], "result": second,
                                "transition": "transfer"}]})
    session.close()
    assert outputs.visualizer.drawn == ["solved {C1}", "2: {C1,C2} transfer"]
    markers = [deserialize_message(data, MarkerArray) for topic, data in log
               if topic.endswith("/markers")]
    assert [m.markers[1].text for m in markers] == ["solved {C1}", "1: {C1} start",
                                                    "2: {C1,C2} transfer"]
    stamps = [(m.markers[0].header.stamp.sec, m.markers[0].header.stamp.nanosec)
              for m in markers[:2]]
    assert stamps[1] > stamps[0]   # the reused drawing carries the time it was sent again
    assert all(m.header.stamp == markers[1].markers[0].header.stamp for m in markers[1].markers)
