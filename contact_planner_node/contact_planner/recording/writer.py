"""One MCAP file per planning request, in the form rosbag2 and Foxglove read.

File layout (MCAP, https://mcap.dev/spec):

* header profile ``ros2``;
* per topic type a schema, encoding ``ros2msg``, name ``pkg/msg/Type``, data the full
  definition as rosbag2 writes it (:mod:`.definitions`);
* per topic a channel, message encoding ``cdr``, metadata ``offered_qos_profiles`` (rosbag2's
  YAML, :mod:`.qos`) and ``topic_type_hash`` (RIHS01, as rosbag2 Jazzy writes it);
* messages serialized with ``rclpy.serialization.serialize_message`` (CDR, little endian),
  then cut to the message's real length with alignment gaps zeroed and padded to 4 bytes,
  i.e. the bytes a subscriber receives (:mod:`.cdr`: rmw_fastrtps' ``serialize_message``
  appends slack bytes); log time = publish time = the time given to
  :meth:`PlanRecorder.record` (ns since the epoch), sequence = per-channel counter;
* chunks compressed with zstd (or lz4), each followed by its message indexes; a chunk is written
  and pushed to the operating system after ``chunk_messages`` messages, ``chunk_bytes`` bytes,
  ``flush_interval_s`` seconds since its first message, or an explicit :meth:`flush`, so that a
  killed process loses at most the chunk being filled;
* on :meth:`close`: a metadata record ``rosbag2`` {``serialized_metadata``: the bag's metadata
  YAML (version 9, as rosbag2's MCAP plugin writes it)}, the data end, the summary (schemas,
  channels, statistics, chunk and metadata indexes, summary offsets) and the footer.

A file that was not closed (SIGKILL, power cut) has no summary: indexed readers fall back to a
scan or refuse it; :func:`.reader.iter_messages` with ``strict=False`` (and ``ros2 bag``'s MCAP
plugin, which scans) read every complete chunk, and :mod:`.recover` (``recover_bag <file>``)
writes a finished copy of them.

Write failures (a full disk, a directory made read-only): the OSError reaches the caller, and
:meth:`PlanRecorder.discard` removes the unfinished file, so that no half-written bag is left;
a recorder that cannot create its file leaves nothing behind either.
"""
from __future__ import annotations

import atexit
import datetime as _dt
import os
import re
import sys
import threading
import time
from pathlib import Path

import yaml
from mcap.writer import CompressionType, Writer

from . import definitions
from .cdr import wire_bytes
from .qos import qos_profile_yaml

__all__ = ["PlanRecorder", "bag_file_name", "sanitize_request_id", "check_directory",
           "is_finished", "rosbag2_metadata_yaml"]

_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

PROFILE = "ros2"
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"
LIBRARY = "contact_planner.recording (python mcap 1.6)"
METADATA_VERSION = 9


def sanitize_request_id(request_id) -> str:
    """A request id made safe as the start of a file name: [A-Za-z0-9._-], at most 80 chars."""
    text = re.sub(r"[^A-Za-z0-9._-]+", "_", str(request_id or "")).strip("._-")
    return text[:80] or "request"


def bag_file_name(request_id, when: _dt.datetime | None = None) -> str:
    """``<sanitized request id>_<UTC time>.mcap``, the time as 20251212T194900.123456Z."""
    when = when or _dt.datetime.now(_dt.timezone.utc)
    stamp = when.astimezone(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S.%fZ")
    return f"{sanitize_request_id(request_id)}_{stamp}.mcap"


def check_directory(directory) -> str | None:
    """Why `directory` cannot hold bags (it cannot be created, is not a directory, a file
    cannot be written in it), or None if it can. Creates it if it is missing."""
    directory = Path(directory)
    if directory.exists() and not directory.is_dir():
        return "is not a directory"
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        return f"cannot be created: {type(exc).__name__}: {exc}"
    if not directory.is_dir():
        return "is not a directory"
    probe = directory / f".write-test-{os.getpid()}-{threading.get_ident()}"
    try:
        with open(probe, "wb") as stream:
            stream.write(b"\0" * 4096)
            stream.flush()
            os.fsync(stream.fileno())
    except OSError as exc:
        return f"cannot be written: {type(exc).__name__}: {exc}"
    finally:
        try:
            probe.unlink()
        except OSError:
            pass
    return None


def is_finished(path) -> bool:
    """True if the file ends with MCAP's closing magic (a finished bag; a killed recorder's
    file does not)."""
    magic = b"\x89MCAP0\r\n"
    try:
        with open(path, "rb") as stream:
            stream.seek(0, os.SEEK_END)
            if stream.tell() < 2 * len(magic):
                return False
            stream.seek(-len(magic), os.SEEK_END)
            return stream.read() == magic
    except OSError:
        return False


def rosbag2_metadata_yaml(file_name: str, topics: dict, first_time, last_time, request_id: str,
                          ros_distro: str) -> str:
    """The ``rosbag2`` metadata record's ``serialized_metadata`` (version 9, as rosbag2's MCAP
    plugin writes it). ``topics``: topic -> (type name, offered QoS YAML, message count)."""
    start = first_time or 0
    duration = (last_time - first_time) if first_time is not None else 0
    count = sum(n for _type, _qos, n in topics.values())
    entries = []
    for topic, (type_name, qos_text, n) in topics.items():
        entries.append({
            "topic_metadata": {
                "name": topic, "type": type_name, "serialization_format": MESSAGE_ENCODING,
                "offered_qos_profiles":
                    (yaml.load(qos_text, Loader=_LOADER) or []) if qos_text else [],
                "type_description_hash": definitions.type_hash(type_name),
            },
            "message_count": n,
        })
    metadata = {
        "version": METADATA_VERSION,
        "storage_identifier": "mcap",
        "relative_file_paths": [file_name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": entries,
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": file_name,
                   "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration},
                   "message_count": count}],
        "custom_data": {"request_id": request_id},
        "ros_distro": ros_distro,
    }
    return yaml.dump(metadata, Dumper=_DUMPER, default_flow_style=False,
                     sort_keys=False).strip()


class _ChunkWriter(Writer):
    """mcap's Writer with a way to end the current chunk now (mcap 1.6 has it as a private)."""

    def end_chunk(self) -> None:
        self._Writer__finalize_chunk()  # pinned mcap==1.6.0; tests/recording cover it


class PlanRecorder:
    """Records what the planner publishes for one planning request into one MCAP file.

    ``PlanRecorder(directory, request_id)`` creates ``directory`` if needed and opens
    ``<directory>/<request_id>_<UTC time>.mcap`` at once (:attr:`path`). Thread safe.
    Use as a context manager, or call :meth:`close` in a ``finally`` (it is idempotent, and safe
    to call from a signal handler: a write it interrupts ends first, see :meth:`_locked_call`).
    """

    def __init__(self, directory, request_id, *, compression: str = "zstd",
                 chunk_messages: int = 64, chunk_bytes: int = 512 * 1024,
                 flush_interval_s: float = 1.0, fsync: bool = False,
                 ros_distro: str | None = None, when: _dt.datetime | None = None):
        if compression not in ("zstd", "lz4", "none"):
            raise ValueError("compression must be 'zstd', 'lz4' or 'none'")
        self.request_id = str(request_id or "")
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._chunk_messages = max(1, int(chunk_messages))
        self._chunk_bytes = max(1, int(chunk_bytes))
        self._flush_interval_s = float(flush_interval_s)
        self._fsync = bool(fsync)
        self._ros_distro = ros_distro or os.environ.get("ROS_DISTRO", "jazzy")
        self._lock = threading.Lock()
        self._closed = False
        self._stream, self.path = self._open_new(bag_file_name(request_id, when))
        self._compression = compression
        self._writer = _ChunkWriter(
            self._stream, chunk_size=2 ** 62,  # chunk ends are decided here, not by size alone
            compression={"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
                         "none": CompressionType.NONE}[compression])
        try:
            self._writer.start(profile=PROFILE, library=LIBRARY)
            self._stream.flush()
        except OSError:  # e.g. a full disk: no empty file left behind
            self._remove_file()
            raise
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str, str]] = {}  # topic -> (id, type, qos yaml)
        self._sequence: dict[int, int] = {}
        self._counts: dict[str, int] = {}
        self._pending_messages = 0
        self._pending_bytes = 0
        self._pending_since = 0.0
        self._first_time = None
        self._last_time = None
        self.message_count = 0
        self.chunks_written = 0
        atexit.register(self.close)

    # --- public API ----------------------------------------------------------------------------
    @property
    def closed(self) -> bool:
        return self._closed

    def record(self, topic: str, msg_type_name: str, ros_msg, qos_profile_yaml=None,
               time_ns: int | None = None) -> None:
        """Record one message as published on ``topic``.

        ``msg_type_name``: ``pkg/msg/Type`` (``pkg/Type`` accepted); ``ros_msg``: the rclpy
        message object (serialized here with ``rclpy.serialization.serialize_message``) or its
        CDR bytes; ``qos_profile_yaml``: the publisher's QoS as rosbag2 YAML, an rclpy
        QoSProfile or a dict (:func:`.qos.qos_profile_yaml`), used when the topic is first seen;
        ``time_ns``: the publication time (ns since the epoch, default now). A topic keeps the
        type it was first recorded with.
        """
        if isinstance(ros_msg, (bytes, bytearray, memoryview)):
            data = bytes(ros_msg)
        else:
            from rclpy.serialization import serialize_message
            data = serialize_message(ros_msg)
        self.record_serialized(topic, msg_type_name, data, qos_profile_yaml, time_ns)

    def record_serialized(self, topic: str, msg_type_name: str, data: bytes,
                          qos_profile_yaml=None, time_ns: int | None = None) -> None:
        """:meth:`record` for a message already in CDR (as ``serialize_message`` gives it or as
        received): stored as a subscriber receives it (:func:`.cdr.wire_bytes`)."""
        type_name = definitions.normalize_type(msg_type_name)
        data = wire_bytes(data, type_name)
        log_time = int(time.time_ns() if time_ns is None else time_ns)
        self._locked_call(self._add_locked, topic, type_name, data, qos_profile_yaml, log_time)

    def flush(self) -> None:
        """End the current chunk and hand it to the operating system (e.g. once per search step)."""
        self._locked_call(self._flush_if_open)

    def close(self) -> str:
        """Finish the file (last chunk, rosbag2 metadata, summary, footer); returns its path.
        An OSError (the file could not be finished) leaves the file closed, unfinished."""
        self._locked_call(self._close_locked)
        return str(self.path)

    def discard(self) -> None:
        """Give the file up after a failed write: close it unfinished and remove it."""
        self._locked_call(self._discard_locked)

    def topics(self) -> dict[str, str]:
        """Topic -> type of what was recorded so far."""
        return self._locked_call(lambda: {t: c[1] for t, c in self._channels.items()})

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

    # --- internals -----------------------------------------------------------------------------
    def _open_new(self, name: str):
        base = self.directory / name
        candidate, n = base, 1
        while True:
            try:
                return open(candidate, "xb"), candidate
            except FileExistsError:
                candidate = base.with_name(f"{base.stem}-{n}{base.suffix}")
                n += 1

    def _locked_call(self, work, *args):
        """work(*args) under the lock, never interrupted by a signal handler.

        Python runs signal handlers in the main thread, between any two bytecodes: a handler
        that raises (KeyboardInterrupt, sys.exit) in the middle of a write leaves a half-written
        message in the chunk, which the close then seals into the file. Called from the main
        thread, the work is therefore done by a thread of its own while the main thread waits;
        a handler that interrupts the wait and closes the recorder waits for the lock, i.e. for
        the write to end.
        """
        if threading.current_thread() is not threading.main_thread() or sys.is_finalizing():
            with self._lock:
                return work(*args)
        outcome = {}

        def run():
            try:
                with self._lock:
                    outcome["value"] = work(*args)
            except BaseException as exc:  # handed to the caller
                outcome["error"] = exc

        worker = threading.Thread(target=run, name="plan-recorder")
        try:
            worker.start()
        except RuntimeError:   # no new threads at interpreter shutdown (atexit)
            with self._lock:
                return work(*args)
        worker.join()
        if "error" in outcome:
            raise outcome["error"]
        return outcome.get("value")

    def _add_locked(self, topic, type_name, data, qos_profile_yaml, log_time) -> None:
        if self._closed:
            raise ValueError(f"recorder of {self.path} is closed")
        channel_id = self._channel(topic, type_name, qos_profile_yaml)
        sequence = self._sequence[channel_id]
        self._sequence[channel_id] = sequence + 1
        self._writer.add_message(channel_id, log_time, data, log_time, sequence)
        self.message_count += 1
        self._counts[topic] += 1
        self._first_time = log_time if self._first_time is None else min(self._first_time,
                                                                        log_time)
        self._last_time = log_time if self._last_time is None else max(self._last_time, log_time)
        now = time.monotonic()
        if self._pending_messages == 0:
            self._pending_since = now
        self._pending_messages += 1
        self._pending_bytes += len(data) + 64
        if (self._pending_messages >= self._chunk_messages
                or self._pending_bytes >= self._chunk_bytes
                or now - self._pending_since >= self._flush_interval_s):
            self._flush_locked()

    def _discard_locked(self) -> None:
        if not self._closed:
            self._closed = True
            atexit.unregister(self.close)
        self._remove_file()

    def _remove_file(self) -> None:
        try:
            self._stream.close()  # a buffered write that fails again is of no matter now
        except OSError:
            pass
        try:
            self.path.unlink()
        except OSError:
            pass

    def _flush_if_open(self) -> None:
        if not self._closed:
            self._flush_locked()

    def _channel(self, topic: str, type_name: str, qos) -> int:
        known = self._channels.get(topic)
        if known is not None:
            if known[1] != type_name:
                raise ValueError(f"topic {topic} was recorded as {known[1]}, not {type_name}")
            return known[0]
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            text = definitions.full_definition(type_name)
            schema_id = self._writer.register_schema(type_name, SCHEMA_ENCODING,
                                                     text.encode("utf-8"))
            self._schemas[type_name] = schema_id
        qos_text = qos_profile_yaml(qos) if qos is not None else ""
        metadata = {"offered_qos_profiles": qos_text}
        digest = definitions.type_hash(type_name)
        if digest:
            metadata["topic_type_hash"] = digest
        channel_id = self._writer.register_channel(topic, MESSAGE_ENCODING, schema_id, metadata)
        self._channels[topic] = (channel_id, type_name, qos_text)
        self._sequence[channel_id] = 0
        self._counts[topic] = 0
        return channel_id

    def _flush_locked(self) -> None:
        if self._pending_messages:
            self._writer.end_chunk()
            self.chunks_written += 1
        self._pending_messages = 0
        self._pending_bytes = 0
        self._stream.flush()
        if self._fsync:
            os.fsync(self._stream.fileno())

    def _close_locked(self) -> None:
        if self._closed:
            return
        self._closed = True
        try:
            atexit.unregister(self.close)
            if self._pending_messages:
                self.chunks_written += 1
            self._writer.add_metadata("rosbag2", {"serialized_metadata": self._metadata_yaml()})
            self._writer.finish()  # ends the last chunk, writes the summary and the footer
            self._stream.flush()
            if self._fsync:
                os.fsync(self._stream.fileno())
        finally:
            self._stream.close()

    def _metadata_yaml(self) -> str:
        topics = {topic: (type_name, qos_text, self._counts[topic])
                  for topic, (_, type_name, qos_text) in self._channels.items()}
        return rosbag2_metadata_yaml(self.path.name, topics, self._first_time, self._last_time,
                                     self.request_id, self._ros_distro)
