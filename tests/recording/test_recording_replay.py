"""Live run -> bag -> replay: a subscriber gets the same messages from the replay as it got live.

A publisher process publishes a planning run as the node does (five topics, their QoS) and
records it; a subscriber process receives it live (raw CDR). The bag must hold exactly what the
subscriber received (topics, types, messages, order); then `replay` publishes the bag and a new
subscriber must receive the same again. Messages are compared deserialised: the CDR bytes of two
serialisations of one message may differ in their alignment padding, which Fast DDS's serializer
does not always zero (a fresh-clone run received 'orl' of 'world' in a MarkerArray's padding,
where the bag's own serialisation had zeros). Every process runs in this test's own DDS domain,
discovery on localhost only.
"""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rclpy.serialization import deserialize_message

from contact_planner.recording import iter_messages, topics
from contact_planner.replay import message_class
from tests.support.ros_harness import private_domain_id

HERE = Path(__file__).resolve().parent
SPACING_S = 0.03


def _domain_id() -> int:
    forced = os.environ.get("CONTACT_PLANNING_RECORDING_DOMAIN_ID")
    return int(forced) if forced else private_domain_id("recording")  # checked empty


@pytest.fixture(scope="module")
def ros_env():
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(_domain_id())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONPATH"] = os.pathsep.join([str(HERE), env.get("PYTHONPATH", "")])
    return env


class _Proc:
    def __init__(self, args, env, log):
        self.log = log
        self.stream = open(log, "w+", encoding="utf-8")
        self.proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=self.stream, text=True,
                                     env=env, start_new_session=True)

    def expect(self, word, timeout=60.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                break
            if line.split() and line.split()[0] == word:
                return line.split()
        self.stop()
        pytest.fail(f"no {word} from {self.proc.args}: see {self.log}:\n{self._log_tail()}")

    def wait(self, timeout=60.0):
        try:
            return self.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.stop()
            pytest.fail(f"{self.proc.args} did not end: {self._log_tail()}")

    def _log_tail(self):
        if not self.stream.closed:
            self.stream.flush()
        return Path(self.log).read_text(encoding="utf-8", errors="replace")[-3000:]

    def stop(self):
        if self.proc.poll() is None:
            for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(self.proc.pid, sig)
                    self.proc.wait(timeout=5)
                    break
                except (subprocess.TimeoutExpired, ProcessLookupError):
                    continue
        self.stream.close()


def _subscribe(tmp_path, name, env, expected, topic_list=()):
    out = tmp_path / f"{name}.jsonl"
    proc = _Proc([sys.executable, str(HERE / "live_subscriber.py"), str(out), str(expected), "60",
                  *topic_list], env, tmp_path / f"{name}.log")
    proc.expect("READY")
    return proc, out


def _received(proc, out):
    proc.expect("RECEIVED")
    assert proc.wait() == 0
    proc.stop()
    return [json.loads(line) for line in out.read_text().splitlines()]


@pytest.fixture(scope="module")
def live_run(tmp_path_factory, ros_env):
    """(bag path, messages received live) of one published and recorded planning run."""
    from recording_helpers import load_sample_plan, sample_messages

    tmp_path = tmp_path_factory.mktemp("live")
    count = sum(1 for m in sample_messages(load_sample_plan(), "x") if m is not None)
    subscriber, out = _subscribe(tmp_path, "live_subscriber", ros_env, count)
    publisher = _Proc([sys.executable, str(HERE / "live_publisher.py"), str(tmp_path / "bags"),
                       str(SPACING_S)], ros_env, tmp_path / "publisher.log")
    try:
        bag = Path(publisher.expect("BAG", timeout=120)[1])
        assert publisher.wait() == 0
        live = _received(subscriber, out)
    finally:
        publisher.stop()
        subscriber.stop()
    assert len(live) == count, f"live subscriber got {len(live)} of {count} messages"
    return bag, live


def _as_tuples(messages):
    """(topic, type, message) per received message (the subscriber's hex CDR), deserialised."""
    return [(m["topic"], m["type"], _deserialised(m["type"], bytes.fromhex(m["data"])))
            for m in messages]


def _deserialised(type_name, data: bytes):
    return deserialize_message(data, message_class(type_name))


def test_bag_holds_what_the_subscriber_received_live(live_run):
    bag, live = live_run
    recorded = [(m.topic, m.type, _deserialised(m.type, m.data)) for m in iter_messages(bag)]
    assert recorded == _as_tuples(live)


def test_replay_gives_a_subscriber_the_same_messages(live_run, tmp_path, ros_env):
    bag, live = live_run
    subscriber, out = _subscribe(tmp_path, "replay_subscriber", ros_env, len(live))
    replay = _Proc([sys.executable, "-m", "contact_planner.replay", str(bag),
                    "--wait-for-subscribers", "20"], ros_env, tmp_path / "replay.log")
    try:
        started = time.monotonic()
        assert replay.wait(timeout=120) == 0, replay._log_tail()
        elapsed = time.monotonic() - started
        replayed = _received(subscriber, out)
    finally:
        replay.stop()
        subscriber.stop()
    assert _as_tuples(replayed) == _as_tuples(live)
    # original timing: the run took (count - 1) spacings at least
    assert elapsed >= (len(live) - 1) * SPACING_S * 0.9


def test_replay_topic_selection_and_rate(live_run, tmp_path, ros_env):
    bag, live = live_run
    events = [m for m in live if m["topic"] == topics.EVENTS]
    subscriber, out = _subscribe(tmp_path, "events_subscriber", ros_env, len(events),
                                 [topics.EVENTS, topics.PLAN])
    replay = _Proc([sys.executable, "-m", "contact_planner.replay", str(bag), "--rate", "4",
                    "--topics", topics.EVENTS, "--wait-for-subscribers", "20"], ros_env,
                   tmp_path / "replay.log")
    try:
        assert replay.wait(timeout=120) == 0, replay._log_tail()
        replayed = _received(subscriber, out)
    finally:
        replay.stop()
        subscriber.stop()
    assert _as_tuples(replayed) == _as_tuples(events)


def test_replay_loop_stops_cleanly_on_sigint(live_run, tmp_path, ros_env):
    bag, _ = live_run
    replay = _Proc([sys.executable, "-m", "contact_planner.replay", str(bag), "--loop",
                    "--rate", "10"], ros_env, tmp_path / "replay.log")
    try:
        time.sleep(1.5)
        assert replay.proc.poll() is None, "a looping replay ended by itself"
        os.killpg(replay.proc.pid, signal.SIGINT)
        assert replay.wait(timeout=20) == 0
        assert "Traceback" not in replay._log_tail()
    finally:
        replay.stop()
