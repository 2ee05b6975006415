"""Foxglove opens the bag: its own TypeScript libraries decode every message of it.

tests/js/decode_bag.mjs reads the bag with @mcap/core (+ @mcap/nodejs, @mcap/support for zstd),
checking CRCs, parses each schema with @foxglove/rosmsg (ros2) and decodes each message with
@foxglove/rosmsg2-serialization's MessageReader: the result must be the published messages.
`npm ci` runs first when tests/js/node_modules is missing (a fresh clone).
"""
import json
import shutil
import subprocess

import pytest
from recording_helpers import JS_DIR, assert_plain_equal

from contact_planner.recording import definitions


def _ensure_node_modules():
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        pytest.skip("Node.js/npm are not installed on this machine (needed to run Foxglove's "
                    "TypeScript MCAP libraries)")
    if not (JS_DIR / "node_modules" / "@mcap" / "core").is_dir():
        done = subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=JS_DIR,
                              capture_output=True, text=True, timeout=600)
        if done.returncode != 0:
            pytest.skip(f"`npm ci` failed in {JS_DIR} (registry unreachable?):\n"
                        f"{done.stdout[-2000:]}\n{done.stderr[-2000:]}")
    return node


@pytest.fixture(scope="module")
def node_binary():
    return _ensure_node_modules()


def _decode(node, path):
    done = subprocess.run([node, str(JS_DIR / "decode_bag.mjs"), str(path)], cwd=JS_DIR,
                          capture_output=True, text=True, timeout=300)
    lines = [json.loads(line) for line in done.stdout.splitlines() if line.strip()]
    errors = [line for line in lines if line["kind"] == "error"]
    assert done.returncode == 0 and not errors, f"{errors}\n{done.stderr[-3000:]}"
    return lines


def test_foxglove_decodes_every_message(node_binary, sample_bag):
    path, expected = sample_bag
    lines = _decode(node_binary, path)
    kinds = [line["kind"] for line in lines]
    assert kinds[0] == "header" and lines[0]["profile"] == "ros2"
    assert {"kind": "footer", "seen": True} in lines

    # stream pass (CRCs of every chunk, the data section and the summary checked): file order
    stream = [line for line in lines if line["kind"] == "stream"]
    assert [(s["topic"], int(s["log_time"])) for s in stream] == \
        [(e["topic"], e["log_time"]) for e in expected]

    channels = {line["topic"]: line for line in lines if line["kind"] == "channel"}
    assert set(channels) == {e["topic"] for e in expected}
    for topic, channel in channels.items():
        type_name = next(e["type"] for e in expected if e["topic"] == topic)
        assert channel["type"] == type_name
        assert channel["schema_encoding"] == "ros2msg"
        assert channel["message_encoding"] == "cdr"
        assert "offered_qos_profiles" in channel["metadata"]
        assert channel["metadata"]["topic_type_hash"] == definitions.type_hash(type_name)
        assert channel["definitions"] >= 1

    (statistics,) = [line for line in lines if line["kind"] == "statistics"]
    assert statistics["message_count"] == len(expected)
    assert statistics["profile"] == "ros2"

    # indexed pass (readMessages with validateCrcs): every message decoded from the schema text
    messages = [line for line in lines if line["kind"] == "message"]
    assert len(messages) == len(expected)
    for i, (got, want) in enumerate(zip(messages, expected)):
        assert got["topic"] == want["topic"], f"message {i}"
        assert got["type"] == want["type"], f"message {i}"
        assert int(got["log_time"]) == want["log_time"], f"message {i}"
        # after the message, only the zero padding to 4 bytes that the wire carries too
        assert got["read_length"] <= got["data_length"] < got["read_length"] + 4, f"message {i}"
        assert got["data_length"] % 4 == 0 and set(got["trailing"]) <= {0}, f"message {i}"
        assert_plain_equal(got["message"], want["plain"], f"message {i} ({want['topic']})")
        if want["json"] is not None:
            assert json.loads(got["message"]["data"]) == want["json"]
