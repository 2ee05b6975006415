"""Reading a planning bag back: its plan, its postures, every message decoded.

Decoding uses the definitions embedded in the bag (``mcap_ros2``'s decoder): no rclpy and no
built workspace needed. ``std_msgs/msg/String`` messages whose text is JSON are returned as the
parsed JSON (events, plan, posture results).
"""
from __future__ import annotations

import json
from pathlib import Path
from typing import Iterator, NamedTuple

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_ros2.decoder import DecoderFactory

from . import topics as _topics

__all__ = ["BagMessage", "ChannelInfo", "iter_messages", "channels", "load_plan",
           "load_postures", "load_posture_results"]


class BagMessage(NamedTuple):
    topic: str
    type: str           # pkg/msg/Type
    msg: object         # decoded message (a dict/list/str for std_msgs/String holding JSON)
    log_time_ns: int
    data: bytes         # the CDR bytes as recorded
    sequence: int = 0


class ChannelInfo(NamedTuple):
    topic: str
    type: str
    offered_qos_profiles: str
    message_count: int | None   # from the summary statistics (None when the file has no summary)


def _decode_string(msg):
    text = msg.data
    try:
        return json.loads(text)
    except (TypeError, ValueError):
        return text


class _Decoders:
    def __init__(self):
        self._factory = DecoderFactory()
        self._by_schema: dict[int, object] = {}

    def decode(self, schema: Schema | None, channel: Channel, data: bytes):
        if schema is None:
            return data
        decoder = self._by_schema.get(schema.id)
        if decoder is None:
            decoder = self._factory.decoder_for(channel.message_encoding, schema)
            if decoder is None:
                raise McapError(f"no decoder for {channel.message_encoding}/{schema.encoding}")
            self._by_schema[schema.id] = decoder
        msg = decoder(data)
        if schema.name in ("std_msgs/msg/String", "std_msgs/String"):
            return _decode_string(msg)
        return msg


def _records_non_strict(path) -> Iterator[object]:
    """Records of a possibly truncated file, chunk contents expanded, up to the damage."""
    with open(path, "rb") as stream:
        reader = StreamReader(stream, emit_chunks=True, validate_crcs=False)
        try:
            for record in reader.records:
                if isinstance(record, Chunk):
                    try:
                        inner = breakup_chunk(record, validate_crc=True)
                    except Exception:  # a damaged chunk: stop at it
                        return
                    yield from inner
                else:
                    yield record
        except Exception:  # EndOfFile / a half-written record after a kill
            return


def iter_messages(path, topics=None, *, strict: bool = True,
                  decode: bool = True) -> Iterator[BagMessage]:
    """Every message of the bag in file order (= recording order), decoded.

    ``topics``: only these topics. ``strict=False`` reads a file that was never finished (a
    killed recorder): every complete chunk, stopping at the first damaged or missing record.
    ``decode=False`` leaves ``msg`` as None (raw CDR only).
    """
    wanted = set(topics) if topics else None
    decoders = _Decoders()
    if strict:
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if wanted is not None and channel.topic not in wanted:
                    continue
                yield _bag_message(schema, channel, message, decoders, decode)
        return
    schemas: dict[int, Schema] = {}
    chans: dict[int, Channel] = {}
    for record in _records_non_strict(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel):
            chans[record.id] = record
        elif isinstance(record, Message):
            channel = chans.get(record.channel_id)
            if channel is None or (wanted is not None and channel.topic not in wanted):
                continue
            yield _bag_message(schemas.get(channel.schema_id), channel, record, decoders, decode)


def _bag_message(schema, channel, message, decoders, decode) -> BagMessage:
    type_name = schema.name if schema is not None else ""
    msg = decoders.decode(schema, channel, message.data) if decode else None
    return BagMessage(channel.topic, type_name, msg, message.log_time, bytes(message.data),
                      message.sequence)


def channels(path) -> dict[str, ChannelInfo]:
    """Topic -> :class:`ChannelInfo` from the bag's summary (or a scan if it has none)."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
    out = {}
    if summary is not None and summary.channels:
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        for cid, channel in summary.channels.items():
            schema = summary.schemas.get(channel.schema_id)
            out[channel.topic] = ChannelInfo(channel.topic, schema.name if schema else "",
                                             channel.metadata.get("offered_qos_profiles", ""),
                                             counts.get(cid))
        return out
    schemas = {}
    for record in _records_non_strict(path):
        if isinstance(record, Schema):
            schemas[record.id] = record
        elif isinstance(record, Channel) and record.topic not in out:
            schema = schemas.get(record.schema_id)
            out[record.topic] = ChannelInfo(record.topic, schema.name if schema else "",
                                            record.metadata.get("offered_qos_profiles", ""), None)
    return out


def _of_stream(path, default_topic, strict):
    """Messages of one of the planner's streams: `default_topic`, or the same name under
    another node name (a planner started with ``-r __node:=...``)."""
    name = default_topic.rsplit("/", 1)[-1]
    try:
        known = list(channels(path))
    except Exception:  # an unfinished file whose start is damaged: read as asked
        known = [default_topic]
    wanted = [t for t in known if t == default_topic or t.rsplit("/", 1)[-1] == name]
    if wanted:
        yield from iter_messages(path, wanted, strict=strict)


def load_plan(path, *, strict: bool = True) -> dict:
    """The plan (the last message on /contact_planner/plan, or <node>/plan) as a dict."""
    plan = None
    for message in _of_stream(path, _topics.PLAN, strict):
        plan = message.msg
    if plan is None:
        raise LookupError(f"{path}: no message on {_topics.PLAN}")
    if not isinstance(plan, dict):
        raise ValueError(f"{path}: the message on {_topics.PLAN} is not a JSON object")
    return plan


def load_postures(path, *, strict: bool = True) -> list[dict]:
    """The posture results of the plan's postures, in plan order (``postures[i].result``)."""
    return [p["result"] for p in load_plan(path, strict=strict).get("postures", [])]


def load_posture_results(path, *, strict: bool = True) -> list[dict]:
    """Every posture result the planner received (/contact_planner/posture_results), in order."""
    return [m.msg for m in _of_stream(path, _topics.POSTURE_RESULTS, strict)]


def load_plan_file(path) -> dict:
    """A plan from a ``.json`` file (the planner's plan_json) or from a bag (``.mcap``)."""
    path = Path(path)
    if path.suffix == ".mcap":
        return load_plan(path)
    with open(path, encoding="utf-8") as stream:
        return json.load(stream)
