"""A finished copy of a bag that was never finished (the planner was killed, the power cut).

    recover_bag recordings/<request_id>_<time>.mcap             # -> <request_id>_<time>.recovered.mcap
    recover_bag <bag> -o fixed.mcap
    python -m contact_planner.recording.recover <bag> [-o OUT]

The planner writes a bag in chunks, one per search step, and finishes it (summary, footer)
when the plan ends or on SIGINT / SIGTERM; after a SIGKILL the file has every chunk written
before the kill but no summary, which indexed readers (rosbag2's ``ros2 bag info``, Foxglove's
file loader) need. This reads the complete chunks (:func:`.reader.iter_messages` with
``strict=False``: it stops at the first damaged or missing record) and writes them again, with
their schemas, channels (QoS metadata included), times and sequence numbers unchanged, then the
rosbag2 metadata record, the summary and the footer, as :class:`.writer.PlanRecorder` does.
The source file is left as it is.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import NamedTuple

from mcap.records import Channel, Message, Schema
from mcap.writer import CompressionType, Writer

from . import topics as _topics
from .reader import _records_non_strict
from .writer import LIBRARY, PROFILE, is_finished, rosbag2_metadata_yaml

__all__ = ["Recovery", "recover", "recovered_path", "main"]


class Recovery(NamedTuple):
    source: Path
    destination: Path
    messages: int
    topics: dict          # topic -> messages recovered
    was_finished: bool    # the source was a finished bag already (the copy is then the same)


def recovered_path(source) -> Path:
    source = Path(source)
    return source.with_name(f"{source.stem}.recovered{source.suffix or '.mcap'}")


def recover(source, destination=None) -> Recovery:
    """Write a finished copy of `source` (default: :func:`recovered_path`). Raises
    FileNotFoundError, FileExistsError (an existing destination is never overwritten) or
    ValueError (not an MCAP file, or nothing readable in it)."""
    source = Path(source)
    destination = Path(destination) if destination is not None else recovered_path(source)
    with open(source, "rb") as stream:
        if stream.read(8) != b"\x89MCAP0\r\n":
            raise ValueError(f"{source}: not an MCAP file")
    records = _records_non_strict(source)
    with open(destination, "xb") as out:
        try:
            counts = _copy(records, out, destination.name)
        except BaseException:
            out.close()
            destination.unlink(missing_ok=True)
            raise
    if not counts:
        destination.unlink(missing_ok=True)
        raise ValueError(f"{source}: no complete chunk holds a message")
    return Recovery(source, destination, sum(counts.values()), counts, is_finished(source))


def _copy(records, out, file_name) -> dict:
    writer = Writer(out, compression=CompressionType.ZSTD)
    writer.start(profile=PROFILE, library=LIBRARY)
    schemas: dict = {}   # id in the source -> Schema
    channels: dict = {}  # id in the source -> Channel
    schema_ids: dict = {}  # id in the source -> id in the copy
    channel_ids: dict = {}
    counts: dict = {}
    first = last = None
    request_id = ""
    for record in records:
        if isinstance(record, Schema):
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            channels.setdefault(record.id, record)
        elif isinstance(record, Message) and record.channel_id in channels:
            channel = channels[record.channel_id]
            if record.channel_id not in channel_ids:
                channel_ids[record.channel_id] = _register(writer, channel, schemas, schema_ids)
            writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                               record.publish_time, record.sequence)
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            first = record.log_time if first is None else min(first, record.log_time)
            last = record.log_time if last is None else max(last, record.log_time)
            if not request_id and channel.topic == _topics.EVENTS:
                request_id = _request_id_of(record.data)
    topic_info = {}
    for source_id, channel in channels.items():
        if source_id in channel_ids:
            schema = schemas.get(channel.schema_id)
            topic_info[channel.topic] = (schema.name if schema else "",
                                         channel.metadata.get("offered_qos_profiles", ""),
                                         counts[channel.topic])
    writer.add_metadata("rosbag2", {"serialized_metadata": rosbag2_metadata_yaml(
        file_name, topic_info, first, last, request_id, os.environ.get("ROS_DISTRO", "jazzy"))})
    writer.finish()
    return counts


def _register(writer, channel, schemas, schema_ids) -> int:
    schema = schemas.get(channel.schema_id)
    if schema is not None and schema.id not in schema_ids:
        schema_ids[schema.id] = writer.register_schema(schema.name, schema.encoding, schema.data)
    return writer.register_channel(channel.topic, channel.message_encoding,
                                   schema_ids.get(channel.schema_id, 0), dict(channel.metadata))


def _request_id_of(cdr: bytes) -> str:
    """The request_id of an event (std_msgs/String CDR holding JSON), "" if unreadable."""
    import json
    try:
        length = int.from_bytes(cdr[4:8], "little")
        return str(json.loads(cdr[8:8 + length - 1].decode("utf-8")).get("request_id", ""))
    except (ValueError, AttributeError, UnicodeDecodeError):
        return ""


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(
        prog="recover_bag", description="Write a finished copy of a planning bag that was never "
        "finished (a planner killed while planning): every complete chunk, then the summary.")
    parser.add_argument("bag", help="the unfinished .mcap file")
    parser.add_argument("-o", "--output", help="where to write the copy "
                        "(default: <bag stem>.recovered.mcap beside it; never overwritten)")
    args = parser.parse_args(argv)
    try:
        result = recover(args.bag, args.output)
    except (OSError, ValueError) as exc:
        print(f"recover_bag: {exc}", file=sys.stderr)
        return 1
    topics = ", ".join(f"{topic} {n}" for topic, n in sorted(result.topics.items()))
    note = " (it was finished already)" if result.was_finished else ""
    print(f"{result.destination}: {result.messages} messages recovered from "
          f"{result.source}{note}: {topics}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
