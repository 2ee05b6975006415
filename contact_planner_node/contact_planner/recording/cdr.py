"""Make ``rclpy.serialization.serialize_message`` output what a subscriber receives on the wire.

With rmw_fastrtps (Jazzy), ``serialize_message`` returns a buffer of the *estimated* serialized
size: the real CDR message followed by up to several bytes of uninitialised memory, and
alignment gaps that are not zeroed. A subscriber in another process (and so ``ros2 bag record``)
gets the message as the RTPS DATA submessage carries it: the exact message padded with zeros to a
multiple of 4 bytes, its alignment gaps holding whatever the sender's reused buffer held there
(often zeros, sometimes the tail of an earlier, longer string). Strict readers refuse the
longer form (``rosbags``: "CDR message size mismatch": it allows at most 3 bytes of padding), so the recorder passes every
message through :func:`wire_bytes`: it walks the CDR encoding (XCDR1, little or big endian, as
ROS 2 uses) along the type's .msg definition, cuts the buffer at the message's end, zeroes the
alignment gaps (so that a bag's bytes depend on the message alone) and pads to 4 bytes, as on
the wire (checked against a live subscriber in
tests/recording/test_recording_replay.py).

No rclpy import.
"""
from __future__ import annotations

import re
from functools import lru_cache

from . import definitions

__all__ = ["wire_bytes", "cdr_length"]

_PRIMITIVE_SIZES = {"bool": 1, "byte": 1, "char": 1, "int8": 1, "uint8": 1, "int16": 2,
                    "uint16": 2, "int32": 4, "uint32": 4, "float32": 4, "int64": 8,
                    "uint64": 8, "float64": 8}
_FIELD = re.compile(r"^\s*([A-Za-z][A-Za-z0-9_/]*)(<=\d+)?(\[(<=)?(\d*)\])?\s+([a-z][a-z0-9_]*)"
                    r"(\s|$)")


class _Unsupported(ValueError):
    pass


@lru_cache(maxsize=None)
def _layout(type_name: str) -> tuple:
    """Fields of a type: (kind, size or nested type, array: None | 'seq' | fixed length)."""
    full = definitions.normalize_type(type_name)
    package = full.split("/")[0]
    text = definitions.msg_file(full).read_text(encoding="utf-8")
    fields = []
    for raw in text.splitlines():
        line = raw.split("#", 1)[0].rstrip()
        if not line.strip():
            continue
        match = _FIELD.match(line)
        if match is None:
            if "=" in line:       # a constant: "int32 ARROW=0" (upper-case name)
                continue
            raise _Unsupported(f"{full}: cannot read the field line {raw!r}")
        base, _bound, array, _bounded, length, _name, _ = match.groups()
        rest = line[match.end(6):].lstrip()
        if rest.startswith("="):
            continue  # constant with a lower-case name (not valid ROS 2, be lenient)
        if base in _PRIMITIVE_SIZES:
            kind, arg = "prim", _PRIMITIVE_SIZES[base]
        elif base == "string":
            kind, arg = "string", 0
        elif base == "wstring":
            raise _Unsupported(f"{full}: wstring fields are not supported")
        else:
            nested = base if "/" in base else f"{package}/{base}"
            kind, arg = "msg", definitions.normalize_type(nested)
        if array is None:
            count = None
        elif length and not _bounded:
            count = int(length)
        else:
            count = "seq"
        fields.append((kind, arg, count))
    return tuple(fields)


# Compiled form of a type: a list of ops. Runs of fixed-size primitives (nested messages
# flattened) become one BLOCK whose advance and alignment gaps are tabulated for each
# position mod 8, so a Pose or a Marker's fixed part is one step, not one per field.
_BLOCK, _STRING, _SEQ_PRIM, _SEQ, _FIXED, _SEQ_BLOCK, _FIXED_BLOCK = range(7)


def _block_table(sizes) -> tuple:
    table = []
    for start in range(8):
        pos, gaps = start, []
        for size in sizes:
            a = min(size, 8)
            new = (pos + a - 1) // a * a
            if new != pos:
                gaps.append((pos - start, new - start))
            pos = new + size
        table.append((pos - start, tuple(gaps)))
    return tuple(table)


@lru_cache(maxsize=None)
def _compiled(type_name: str) -> tuple:
    flat = []      # ("prim", size) | op tuples

    def flatten(name):
        for kind, arg, count in _layout(name):
            if count is None:
                if kind == "prim":
                    flat.append(("prim", arg))
                elif kind == "string":
                    flat.append((_STRING,))
                else:
                    flatten(arg)
            elif kind == "prim":
                if count == "seq":
                    flat.append((_SEQ_PRIM, arg))
                else:
                    flat.extend([("prim", arg)] * count)
            else:
                element = _compiled(arg) if kind == "msg" else ((_STRING,),)
                single = len(element) == 1 and element[0][0] == _BLOCK
                if count == "seq":
                    flat.append((_SEQ_BLOCK, element[0][1]) if single else (_SEQ, element))
                else:
                    flat.append((_FIXED_BLOCK, count, element[0][1]) if single
                                else (_FIXED, count, element))

    flatten(type_name)
    ops, run = [], []
    for item in flat + [None]:
        if item is not None and item[0] == "prim":
            run.append(item[1])
            continue
        if run:
            ops.append((_BLOCK, _block_table(run)))
            run = []
        if item is not None:
            ops.append(item)
    return tuple(ops)


class _Walker:
    __slots__ = ("buf", "size", "gaps", "little")

    def __init__(self, buf, little: bool):
        self.buf = buf
        self.size = len(buf)
        self.gaps = []
        self.little = little

    def uint32(self, pos: int) -> tuple[int, int]:
        aligned = (pos + 3) & ~3
        if aligned != pos:
            self.gaps.append((pos, aligned))
        end = aligned + 4
        if end > self.size:
            raise _Unsupported("message runs past the buffer")
        return int.from_bytes(self.buf[aligned:end], "little" if self.little else "big"), end

    def blocks(self, table, pos: int, n: int) -> int:
        """n consecutive elements of one block type (a sequence or array of fixed-size
        messages, e.g. geometry_msgs/Point[])."""
        gaps = self.gaps
        while n > 0:
            advance, block_gaps = table[pos & 7]
            if not block_gaps and advance % 8 == 0:
                # every element from here on starts at this position mod 8: same advance
                return pos + n * advance
            for a, b in block_gaps:
                gaps.append((pos + a, pos + b))
            pos += advance
            n -= 1
        return pos

    def run(self, ops, pos: int) -> int:
        for op in ops:
            kind = op[0]
            if kind == _BLOCK:
                advance, block_gaps = op[1][pos & 7]
                for a, b in block_gaps:
                    self.gaps.append((pos + a, pos + b))
                pos += advance
            elif kind == _STRING:
                length, pos = self.uint32(pos)   # includes the terminating NUL
                pos += length
            elif kind == _SEQ_PRIM:
                n, pos = self.uint32(pos)
                if n:
                    size = op[1]
                    a = min(size, 8)
                    aligned = (pos + a - 1) // a * a
                    if aligned != pos:
                        self.gaps.append((pos, aligned))
                    pos = aligned + n * size
            elif kind == _SEQ_BLOCK:
                n, pos = self.uint32(pos)
                if n:
                    pos = self.blocks(op[1], pos, n)
            elif kind == _FIXED_BLOCK:
                pos = self.blocks(op[2], pos, op[1])
            elif kind == _SEQ:
                n, pos = self.uint32(pos)
                for _ in range(n):
                    pos = self.run(op[1], pos)
            else:  # _FIXED
                for _ in range(op[1]):
                    pos = self.run(op[2], pos)
            if pos > self.size:
                raise _Unsupported("message runs past the buffer")
        return pos


def cdr_length(data: bytes, type_name: str) -> int:
    """Length (with the 4-byte encapsulation header) of the CDR message at the start of data."""
    return 4 + _walk(data, type_name)[0]


def _walk(data: bytes, type_name: str):
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise _Unsupported("not a plain CDR encapsulation")
    walker = _Walker(memoryview(data)[4:], little=bool(data[1]))
    end = walker.run(_compiled(definitions.normalize_type(type_name)), 0)
    if end > len(data) - 4:
        raise _Unsupported("message runs past the buffer")
    return end, walker.gaps


def wire_bytes(data: bytes, type_name: str) -> bytes:
    """``data`` cut to the CDR message's length, alignment gaps zeroed, zero-padded to a
    multiple of 4 bytes (as a subscriber receives it); ``data`` unchanged when the type cannot
    be walked (an unsupported field type, a malformed buffer)."""
    try:
        length, gaps = _walk(data, type_name)
    except (_Unsupported, definitions.DefinitionNotFound, ValueError, IndexError):
        return bytes(data)
    end = 4 + length
    out = bytearray(data[:end])
    for start, stop in gaps:
        out[4 + start:4 + stop] = bytes(stop - start)
    out.extend(bytes(-end % 4))
    return bytes(out)
