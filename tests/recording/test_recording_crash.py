"""A recorder killed with SIGKILL leaves every chunk written before the kill readable; SIGTERM
handled by closing the recorder (from a signal handler, even in the middle of a write) leaves a
finished file."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest
from mcap.reader import make_reader

from contact_planner.recording import iter_messages

WRITER = textwrap.dedent("""
    import json, signal, sys, time
    from std_msgs.msg import String
    from contact_planner.recording import PlanRecorder

    directory, mode = sys.argv[1], sys.argv[2]
    recorder = PlanRecorder(directory, "crash " + mode, chunk_messages=10, flush_interval_s=3600)
    print("PATH", recorder.path, flush=True)
    if mode == "sigterm":
        def on_term(signum, frame):
            recorder.close()          # may land in the middle of record(): closes right after
            sys.exit(0)
        signal.signal(signal.SIGTERM, on_term)
    chunks, i = 0, 0
    while True:
        payload = json.dumps({"seq": i, "pad": "x" * (i % 50)})
        recorder.record("/contact_planner/events", "std_msgs/msg/String", String(data=payload),
                        {"depth": 1000}, 1_000_000_000 + i)
        i += 1
        if recorder.chunks_written != chunks:
            chunks = recorder.chunks_written
            print("FLUSHED", chunks * 10, flush=True)
        if mode == "pending" and i == 35:
            print("IDLE", i, flush=True)
            time.sleep(600)
        if mode == "sigterm" and i % 10 == 0:
            print("WROTE", i, flush=True)
""")


def _start(tmp_path, mode):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(tmp_path), mode],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            start_new_session=True)
    first = proc.stdout.readline().split()
    assert first and first[0] == "PATH", proc.stderr.read()
    return proc, first[1]


def _read_until(proc, predicate, timeout=60.0):
    deadline = time.monotonic() + timeout
    last = None
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        last = line.split()
        if predicate(last):
            return last
    proc.kill()
    pytest.fail(f"writer did not get there (last line {last}): {proc.stderr.read()[-2000:]}")


def _recovered(path):
    return [m.msg["seq"] for m in iter_messages(path, strict=False)]


def test_sigkill_with_a_pending_chunk_loses_only_that_chunk(tmp_path):
    proc, path = _start(tmp_path, "pending")
    try:
        _read_until(proc, lambda words: words[0] == "IDLE")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    # 35 written, 3 chunks of 10 flushed, 5 in the chunk being filled: lost
    assert _recovered(path) == list(range(30))


def test_sigkill_while_writing_keeps_every_flushed_chunk(tmp_path):
    proc, path = _start(tmp_path, "running")
    try:
        words = _read_until(proc, lambda w: w[0] == "FLUSHED" and int(w[1]) >= 300)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)   # at once: the writer is in the middle of writing
        proc.wait(timeout=30)
    flushed = int(words[1])
    recovered = _recovered(path)
    assert len(recovered) >= flushed
    assert recovered == list(range(len(recovered)))      # a clean prefix, in order
    assert len(recovered) % 10 == 0                       # whole chunks only
    # the unfinished file has no summary: the strict (indexed) read does not pass silently
    with open(path, "rb") as stream, pytest.raises(Exception):
        list(make_reader(stream).iter_messages())


def test_sigterm_handler_closing_the_recorder_leaves_a_finished_file(tmp_path):
    proc, path = _start(tmp_path, "sigterm")
    try:
        _read_until(proc, lambda w: w[0] == "WROTE" and int(w[1]) >= 200)
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=30) == 0, proc.stderr.read()[-2000:]
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        seqs = [int(m.data[8:].decode("utf-8", "replace").split(",")[0].split(":")[1])
                for _, _, m in reader.iter_messages(log_time_order=False)]
    assert summary is not None and summary.statistics.message_count == len(seqs) >= 200
    assert seqs == list(range(len(seqs)))
    assert [m.msg["seq"] for m in iter_messages(path)] == seqs


def test_a_signal_handler_that_closes_and_raises_mid_write_leaves_a_finished_file(tmp_path):
    """The signal lands while a message is being written (the write signals the process itself
    and lingers): a handler that closes the recorder and raises, as sys.exit or Ctrl-C do, must
    find the write finished, so the closed file holds every message. Python runs handlers in
    the main thread between bytecodes: a write done by the main thread itself is cut in two."""
    from std_msgs.msg import String
    from contact_planner.recording import PlanRecorder

    recorder = PlanRecorder(tmp_path, "signal mid write")
    for i in range(5):
        recorder.record("/contact_planner/events", "std_msgs/msg/String", String(data=f"m{i}"))
    writer_add = recorder._writer.add_message

    def add_with_a_signal_inside(channel_id, log_time, data, publish_time, sequence=0):
        os.kill(os.getpid(), signal.SIGUSR1)
        time.sleep(0.2)            # the handler has had every chance to run by now
        writer_add(channel_id, log_time, data, publish_time, sequence)

    class Interrupted(Exception):
        pass

    def on_signal(signum, frame):
        recorder.close()
        raise Interrupted

    recorder._writer.add_message = add_with_a_signal_inside
    previous = signal.signal(signal.SIGUSR1, on_signal)
    try:
        with pytest.raises(Interrupted):
            recorder.record("/contact_planner/events", "std_msgs/msg/String", String(data="m5"))
            time.sleep(1.0)        # the handler may also run once the record call has returned
    finally:
        signal.signal(signal.SIGUSR1, previous)
    assert recorder.closed
    with open(recorder.path, "rb") as stream:
        reader = make_reader(stream)
        assert reader.get_summary().statistics.message_count == 6
    assert [m.msg for m in iter_messages(recorder.path)] == [f"m{i}" for i in range(6)]


def test_recover_writes_a_finished_copy_of_a_killed_recorders_bag(tmp_path):
    """The documented recovery of a SIGKILLed planner's bag: `python -m
    contact_planner.recording.recover <bag>` writes a copy that indexed readers (mcap's strict
    reader, rosbags as rosbag2 would) open, with every message of the complete chunks, their
    times, and the channels' QoS metadata."""
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    from contact_planner.recording import is_finished, recover
    proc, path = _start(tmp_path, "running")
    try:
        _read_until(proc, lambda w: w[0] == "FLUSHED" and int(w[1]) >= 100)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=30)
    recovered = _recovered(path)
    assert not is_finished(path)
    cli = subprocess.run([sys.executable, "-m", "contact_planner.recording.recover", path],
                         capture_output=True, text=True, timeout=120)
    assert cli.returncode == 0, cli.stderr
    copy = tmp_path / (os.path.basename(path)[:-len(".mcap")] + ".recovered.mcap")
    assert str(copy) in cli.stdout and is_finished(copy)
    with open(copy, "rb") as stream:   # strict: summary and footer
        reader = make_reader(stream)
        summary = reader.get_summary()
        messages = list(reader.iter_messages())
    assert summary.statistics.message_count == len(recovered) == len(messages)
    assert [m.log_time for _s, _c, m in messages] == [1_000_000_000 + i for i in recovered]
    (channel,) = summary.channels.values()
    assert "reliability: reliable" in channel.metadata["offered_qos_profiles"]
    with AnyReader([copy], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as bag:
        assert bag.message_count == len(recovered)
    assert [m.msg["seq"] for m in iter_messages(copy)] == recovered
    # the source is left alone, and a second run never overwrites the copy
    assert not is_finished(path)
    again = subprocess.run([sys.executable, "-m", "contact_planner.recording.recover", path],
                           capture_output=True, text=True, timeout=120)
    assert again.returncode == 1 and "exists" in again.stderr
    with pytest.raises(ValueError, match="not an MCAP file"):
        not_a_bag = tmp_path / "notes.mcap"
        not_a_bag.write_text("hello")
        recover(not_a_bag)
