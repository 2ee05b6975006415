"""The recorder stores messages as a subscriber receives them, not as serialize_message pads them.

rclpy's serialize_message (rmw_fastrtps) returns an estimated-size buffer: slack bytes after the
message and unzeroed alignment gaps. wire_bytes cuts and cleans it; the result must equal what
rosbags' own CDR serializer produces for the same message (plus the zero padding to 4 bytes
that the RTPS wire adds), for random messages of the planner's types.
"""
import random

import pytest
from rclpy.serialization import deserialize_message, serialize_message

from contact_planner.recording.cdr import cdr_length, wire_bytes


@pytest.fixture(scope="module")
def typestore():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _random_marker_array(rng):
    from geometry_msgs.msg import Point
    from std_msgs.msg import ColorRGBA
    from visualization_msgs.msg import Marker, MarkerArray, UVCoordinate

    array = MarkerArray()
    for _ in range(rng.randint(0, 4)):
        m = Marker()
        m.header.frame_id = "f" * rng.randint(0, 5)
        m.header.stamp.sec = rng.randint(0, 2 ** 31 - 1)
        m.ns, m.text = "n" * rng.randint(0, 7), "t" * rng.randint(0, 9)
        m.id, m.type = rng.randint(-5, 5), rng.randint(0, 12)
        m.pose.position.x, m.scale.z, m.color.a = rng.random(), rng.random(), rng.random()
        m.points = [Point(x=rng.random(), z=-rng.random()) for _ in range(rng.randint(0, 6))]
        m.colors = [ColorRGBA(r=rng.random()) for _ in range(rng.randint(0, 3))]
        m.frame_locked = rng.random() < 0.5
        m.texture.format = "x" * rng.randint(0, 3)
        m.texture.data = [rng.randint(0, 255) for _ in range(rng.randint(0, 7))]
        m.uv_coordinates = [UVCoordinate(u=rng.random()) for _ in range(rng.randint(0, 3))]
        m.mesh_file.filename = "q" * rng.randint(0, 4)
        m.mesh_file.data = [rng.randint(0, 255) for _ in range(rng.randint(0, 5))]
        m.mesh_use_embedded_materials = rng.random() < 0.5
        array.markers.append(m)
    return array


def _random_joint_state(rng):
    from sensor_msgs.msg import JointState

    msg = JointState()
    msg.header.frame_id = "w" * rng.randint(0, 6)
    msg.name = ["j" * rng.randint(0, 5) for _ in range(rng.randint(0, 4))]
    msg.position = [rng.random() for _ in range(rng.randint(0, 4))]
    msg.velocity = [rng.random() for _ in range(rng.randint(0, 2))]
    msg.effort = [rng.random() for _ in range(rng.randint(0, 3))]
    return msg


def _random_string(rng):
    from std_msgs.msg import String

    return String(data="é" * rng.randint(0, 3) + "s" * rng.randint(0, 40))


@pytest.mark.parametrize("make, type_name", [
    (_random_marker_array, "visualization_msgs/msg/MarkerArray"),
    (_random_joint_state, "sensor_msgs/msg/JointState"),
    (_random_string, "std_msgs/msg/String"),
])
def test_wire_bytes_equal_an_independent_serializer(typestore, make, type_name):
    rng = random.Random(type_name)
    for trial in range(150):
        msg = make(rng)
        raw = serialize_message(msg)
        wire = wire_bytes(raw, type_name)
        # float32 fields round on the wire: compare with what the padded form decodes to
        assert deserialize_message(wire, type(msg)) == deserialize_message(raw, type(msg)), trial
        reference = bytes(typestore.serialize_cdr(typestore.deserialize_cdr(wire, type_name),
                                                  type_name))
        assert wire == reference + bytes(-len(reference) % 4), trial
        assert cdr_length(raw, type_name) == len(reference)
        assert wire_bytes(wire, type_name) == wire                  # idempotent


def test_unwalkable_input_is_left_alone():
    assert wire_bytes(b"\x00\x01\x00\x00\xff\xff\xff\x7f", "std_msgs/msg/String") == \
        b"\x00\x01\x00\x00\xff\xff\xff\x7f"
    assert wire_bytes(b"\x07\x07", "std_msgs/msg/String") == b"\x07\x07"
