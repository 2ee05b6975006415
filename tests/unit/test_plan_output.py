"""PlanSession: the search hands output over and does not wait; the session's threads publish
it in order (per topic), the text without waiting for drawings, and the plan last, once its
postures are drawn and the bag is finished (the bag's completeness rests on that). Recording
faults: the plan is still sent, its recording says why, no unfinished bag is left."""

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


def _outputs(record=False, recording_dir=None):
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
    return SimpleNamespace(node=node, record=record, recording_dir=recording_dir,
                           visualizer=GatedVisualizer(),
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
    session.wait_closed()
    # text in the order handed over; drawings in theirs; the plan last, after its drawings
    topics = _topics(log)
    assert [t for t in topics if t != "markers"] == ["events", "posture_results",
                                                     "posture_results", "events", "plan"]
    assert topics.count("markers") == 2 and topics[-2:] == ["markers", "plan"]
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
    session.wait_closed()
    assert _topics(log).count("markers") == 3


def test_the_events_do_not_wait_for_drawings_the_plan_does():
    outputs, log = _outputs()
    outputs.visualizer.gate.clear()
    session = PlanSession(outputs, "r2b")
    session.results([{"status": "solved", "contact_ids": ["C1"]}] * 3)
    session.event({"kind": "finished"})
    deadline = time.monotonic() + 10
    while "events" not in _topics(log) and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _topics(log) == ["posture_results"] * 3 + ["events"]  # drawings still blocked
    sent = []
    waiter = threading.Thread(target=lambda: sent.append(
        session.plan({"status": "goal_reached", "postures": []}, timeout=10.0)))
    waiter.start()
    waiter.join(0.3)
    assert not sent and "plan" not in _topics(log)
    outputs.visualizer.gate.set()
    waiter.join(10)
    assert sent and sent[0]["recording"] is None  # recording off
    assert _topics(log)[-4:] == ["markers"] * 3 + ["plan"]
    session.close()
    assert session.wait_closed(10.0)


def test_a_failing_drawing_does_not_stop_what_follows():
    outputs, log = _outputs()
    session = PlanSession(outputs, "r3")
    session.results([{"status": "solved", "undrawable": True, "contact_ids": ["C1"]}])
    session.event({"kind": "finished"})
    session.close()
    session.wait_closed()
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
    session.wait_closed()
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
    session.wait_closed()
    assert outputs.visualizer.drawn == ["solved {C1}", "2: {C1,C2} transfer"]
    markers = [deserialize_message(data, MarkerArray) for topic, data in log
               if topic.endswith("/markers")]
    assert [m.markers[1].text for m in markers] == ["solved {C1}", "1: {C1} start",
                                                    "2: {C1,C2} transfer"]
    stamps = [(m.markers[0].header.stamp.sec, m.markers[0].header.stamp.nanosec)
              for m in markers[:2]]
    assert stamps[1] > stamps[0]   # the reused drawing carries the time it was sent again
    assert all(m.header.stamp == markers[1].markers[0].header.stamp for m in markers[1].markers)


# --------------------------------------------------------------------------------------------
# Recording faults: the plan is still sent, with recording.error; no unfinished bag is left
# --------------------------------------------------------------------------------------------
class _FillingFile:
    """A bag file on a disk with `room` bytes left: a write beyond fails as on a full disk."""

    def __init__(self, stream, room):
        self._stream, self.room = stream, room

    def write(self, data):
        if len(data) > self.room:
            import errno
            import os
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self.room -= len(data)
        return self._stream.write(data)

    def __getattr__(self, name):
        return getattr(self._stream, name)


def _disk_with_room(monkeypatch, room):
    from contact_planner.recording import writer
    original = writer.PlanRecorder._open_new

    def open_new(self, name):
        stream, path = original(self, name)
        return _FillingFile(stream, room), path
    monkeypatch.setattr(writer.PlanRecorder, "_open_new", open_new)


def _a_plan(session, n_results=3):
    import secrets  # text that zstd cannot shrink, so that the chunks fill the disk
    for i in range(n_results):
        session.event({"kind": "child_solved", "n": i, "pad": secrets.token_hex(1000)})
        session.results([{"status": "solved", "contact_ids": [f"C{i}"],
                          "pad": secrets.token_hex(1000)}])
    session.event({"kind": "finished"})
    return session.plan({"status": "goal_reached", "request_id": session.request_id,
                         "postures": [{"contacts": ["C0"], "result": {"status": "solved"}}]})


def _published_plan(log):
    (data,) = [entry[1] for entry in log if entry[0] == "/contact_planner/plan"]
    return json.loads(deserialize_message(data, String).data)


def test_a_disk_that_fills_during_the_plan_still_sends_the_plan_with_recording_error(
        tmp_path, monkeypatch):
    _disk_with_room(monkeypatch, room=6000)  # the header and a first chunk, not the rest
    outputs, log = _outputs(record=True, recording_dir=tmp_path)
    session = PlanSession(outputs, "full-disk")
    sent = _a_plan(session)
    session.close()
    assert session.wait_closed(10.0)
    recording = sent["recording"]
    assert recording["path"] is None and "No space left on device" in recording["error"], sent
    assert "the unfinished bag was removed" in recording["error"]
    assert _published_plan(log)["recording"] == recording  # what subscribers got says so too
    assert list(tmp_path.iterdir()) == []                # no partial bag, no empty file
    assert _topics(log).count("events") == 4 and _topics(log).count("markers") == 4


def test_a_disk_full_from_the_start_leaves_no_empty_file(tmp_path, monkeypatch):
    _disk_with_room(monkeypatch, room=0)
    outputs, log = _outputs(record=True, recording_dir=tmp_path)
    session = PlanSession(outputs, "no-room")
    sent = _a_plan(session, n_results=1)
    session.wait_closed(10.0)
    assert sent["recording"]["path"] is None
    assert sent["recording"]["error"].startswith(f"cannot create a bag in recording_dir {tmp_path}")
    assert list(tmp_path.iterdir()) == []


def test_a_recording_dir_that_cannot_exist_still_sends_the_plan(tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    outputs, log = _outputs(record=True, recording_dir=blocker / "bags")
    session = PlanSession(outputs, "no-dir")
    sent = _a_plan(session, n_results=1)
    session.wait_closed(10.0)
    assert sent["status"] == "goal_reached" and sent["recording"]["path"] is None
    assert f"recording_dir {blocker / 'bags'}" in sent["recording"]["error"]
    assert _published_plan(log)["recording"] == sent["recording"]


def test_a_recorded_plan_names_its_finished_bag(tmp_path):
    from contact_planner.recording import is_finished, load_plan
    outputs, log = _outputs(record=True, recording_dir=tmp_path)
    session = PlanSession(outputs, "fine")
    sent = _a_plan(session)
    session.wait_closed(10.0)
    path = sent["recording"]["path"]
    assert set(sent["recording"]) == {"path"} and is_finished(path)
    assert load_plan(path) == sent == _published_plan(log)


def test_a_bag_that_cannot_be_finished_is_removed_and_the_plan_says_so(tmp_path):
    outputs, log = _outputs(record=True, recording_dir=tmp_path)
    session = PlanSession(outputs, "late")
    outputs.visualizer.gate.clear()  # the plan's drawings wait: the bag is still open
    for i in range(2):
        session.results([{"status": "solved", "contact_ids": [f"C{i}"]}])
    result = threading.Thread(target=lambda: log.append(("sent", session.plan(
        {"status": "goal_reached", "postures": []}))))
    result.start()
    time.sleep(0.2)
    recorder = session.recorder  # the disk fills now: the end of the bag cannot be written
    recorder._stream = _FillingFile(recorder._stream, 0)
    recorder._writer._Writer__stream = recorder._stream
    outputs.visualizer.gate.set()
    result.join(10)
    (sent,) = [entry[1] for entry in log if entry[0] == "sent"]
    assert sent["recording"]["path"] is None and "No space left" in sent["recording"]["error"]
    assert _published_plan(log)["recording"] == sent["recording"]
    session.wait_closed(10.0)
    assert list(tmp_path.iterdir()) == []


def test_check_directory_names_what_is_wrong(tmp_path):
    from contact_planner.recording import check_directory
    assert check_directory(tmp_path / "new" / "bags") is None and (tmp_path / "new").is_dir()
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert "is not a directory" in check_directory(blocker)
    assert "cannot be created" in check_directory(blocker / "bags")
