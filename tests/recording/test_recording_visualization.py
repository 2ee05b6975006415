"""Markers and joint states of postures: geometry by forward kinematics, clean replacement."""
import math
import xml.etree.ElementTree as ET
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from recording_helpers import MODEL_DIRS, REPO

from contact_planner.visualization import (FORCE_SCALE_M_PER_N, PostureVisualizer,
                                           quaternion_to_matrix)

CONFIG = REPO / "config"


@pytest.fixture(scope="module")
def visualizer():
    return PostureVisualizer(MODEL_DIRS)


def _collision_kinds(urdf: Path) -> Counter:
    """Collision elements of a URDF by geometry tag, read from the XML (not by Pinocchio)."""
    root = ET.parse(urdf).getroot()
    kinds = Counter()
    for collision in root.iter("collision"):
        geometry = collision.find("geometry")
        kinds[geometry[0].tag] += 1
    return kinds


def test_every_collision_primitive_becomes_markers(visualizer, sample_plan):
    from visualization_msgs.msg import Marker

    result = sample_plan["postures"][1]["result"]
    array = visualizer.marker_array(result, stamp=123)
    assert array.markers[0].action == Marker.DELETEALL
    for name, entity in result["entities"].items():
        kinds = _collision_kinds(CONFIG / entity["model"])
        markers = [m for m in array.markers if m.ns == f"{name}/collision"]
        types = Counter(m.type for m in markers)
        # box -> CUBE; cylinder (capsule) -> CYLINDER + 2 SPHEREs; sphere -> SPHERE
        assert types[Marker.CUBE] == kinds["box"]
        assert types[Marker.CYLINDER] == kinds["cylinder"]
        assert types[Marker.SPHERE] == 2 * kinds["cylinder"] + kinds["sphere"]
        assert [m.id for m in markers] == list(range(len(markers)))
    for m in array.markers[1:]:
        assert m.header.frame_id == "world"
        assert (m.header.stamp.sec, m.header.stamp.nanosec) == (0, 123)
        q = m.pose.orientation
        assert math.isclose(q.x ** 2 + q.y ** 2 + q.z ** 2 + q.w ** 2, 1.0, rel_tol=1e-9)


def test_posture_k_plus_1_replaces_posture_k(visualizer, sample_plan):
    """Each array clears what came before (DELETEALL first), and a model's primitives keep their
    namespace and id from one posture to the next."""
    from visualization_msgs.msg import Marker

    arrays = [visualizer.marker_array(p["result"]) for p in sample_plan["postures"]]
    keys = []
    for array in arrays:
        assert array.markers[0].action == Marker.DELETEALL
        ids = [(m.ns, m.id) for m in array.markers[1:]]
        assert len(ids) == len(set(ids)), "duplicate (ns, id) in one array"
        keys.append({k for k in ids if k[0].endswith("/collision")})
    assert all(k == keys[0] for k in keys)
    # the contact markers follow the contacts: 1 patch, 4 points, 4 arrows, 1 label per contact
    for array, posture in zip(arrays, sample_plan["postures"]):
        n = len(posture["result"]["contacts"])
        ns = Counter(m.ns for m in array.markers)
        assert (ns["contacts/patches"], ns["contacts/points"], ns["contacts/forces"],
                ns["contacts/labels"]) == (n, 4 * n, 4 * n, n)


def test_contact_geometry_agrees_with_the_result(visualizer, sample_plan):
    """Forward kinematics here puts pad A's rectangle corners on the result's contact points,
    and those points on the object's surface B; force arrows are |f| * scale long."""
    for posture in sample_plan["postures"]:
        result = posture["result"]
        scene = visualizer.scene(result)
        array = visualizer.marker_array(result)
        arrows = [m for m in array.markers if m.ns == "contacts/forces"]
        k = 0
        for contact, view in zip(result["contacts"], scene.contacts):
            corners = view.patch_corners()
            for point in contact["points"]:
                p = np.asarray(point["position"])
                assert np.min(np.linalg.norm(corners - p, axis=1)) < 1e-6
                # on B: in the object's frame, on the surface's plane
                b = contact["surfaces"][1]
                base = result["entities"][b["entity"]]["base"]
                local = quaternion_to_matrix(base["quaternion"]).T @ (
                    p - np.asarray(base["position"]))
                surface_r = quaternion_to_matrix(b["placement"]["quaternion"])
                in_surface = surface_r.T @ (local - np.asarray(b["placement"]["position"]))
                assert abs(in_surface[2]) < 1e-5
                assert abs(in_surface[0]) <= b["half_extents"][0] + 1e-6
                assert abs(in_surface[1]) <= b["half_extents"][1] + 1e-6
                arrow = arrows[k]
                k += 1
                start = np.array([arrow.points[0].x, arrow.points[0].y, arrow.points[0].z])
                end = np.array([arrow.points[1].x, arrow.points[1].y, arrow.points[1].z])
                assert np.allclose(start, p)
                assert np.allclose(end - start, np.asarray(point["force"]) * FORCE_SCALE_M_PER_N)
        active = {(s.entity, s.link) for s in scene.shapes if s.role == "pad_active"}
        assert active == {(c["surfaces"][0]["entity"], c["surfaces"][0]["link"])
                          for c in result["contacts"]}


def test_shared_model_keeps_entities_apart(visualizer):
    """Two entities of one URDF (cached once) are each placed by their own joints and base."""
    entity = {"kind": "fixed_robot", "model": "robots/iiwa_platform.urdf",
              "base": {"position": [0, 0, 0], "quaternion": [0, 0, 0, 1]}, "joints": {}}
    bent = dict(entity, joints={"left_a2": 1.0})
    moved = dict(entity, base={"position": [0, -3.2, 0], "quaternion": [0, 0, 0, 1]})
    scene = visualizer.scene({"entities": {"a": bent, "b": moved}, "contacts": []})
    pad_a = next(s for s in scene.shapes if s.entity == "a" and s.link == "left_pad")
    pad_b = next(s for s in scene.shapes if s.entity == "b" and s.link == "left_pad")
    assert pad_a.position[2] < 1.2            # bent down
    assert np.allclose(pad_b.position[:2], [0.0, -2.4], atol=1e-9)   # straight up at y=-3.2+0.8
    assert pad_b.position[2] > 1.3


def test_joint_states_per_robot(visualizer, sample_plan):
    result = sample_plan["postures"][0]["result"]
    states = visualizer.joint_states(result, stamp=5)
    robots = [n for n, e in result["entities"].items() if e["kind"].endswith("robot")]
    assert len(states) == len(robots)
    for state, robot in zip(states, robots):
        joints = result["entities"][robot]["joints"]
        assert list(state.name) == [f"{robot}/{j}" for j in joints]
        assert list(state.position) == [float(v) for v in joints.values()]
        assert len(state.effort) == len(joints)
        assert (state.header.stamp.sec, state.header.stamp.nanosec) == (0, 5)


def test_unknown_model_is_reported_not_fatal(visualizer):
    scene = visualizer.scene({"entities": {"x": {"kind": "object", "model": "nope.urdf"}},
                              "contacts": []})
    assert scene.shapes == [] and scene.warnings


def test_rviz_and_foxglove_configs_show_the_markers():
    import json

    import yaml

    from contact_planner.recording import topics

    rviz = yaml.safe_load((CONFIG / "rviz" / "plan.rviz").read_text())
    manager = rviz["Visualization Manager"]
    assert manager["Global Options"]["Fixed Frame"] == "world"
    (markers,) = [d for d in manager["Displays"]
                  if d["Class"] == "rviz_default_plugins/MarkerArray"]
    assert markers["Topic"]["Value"] == topics.MARKERS and markers["Enabled"] is True

    layout = json.loads((CONFIG / "foxglove" / "plan_layout.json").read_text())
    panels = layout["configById"]

    def leaves(node):
        if isinstance(node, str):
            return [node]
        return leaves(node["first"]) + leaves(node["second"])

    assert sorted(leaves(layout["layout"])) == sorted(panels)
    (three_d,) = [v for k, v in panels.items() if k.startswith("3D!")]
    assert three_d["topics"][topics.MARKERS]["visible"] is True
    assert three_d["followTf"] == "world"
    raw_topics = {v["topicPath"] for k, v in panels.items() if k.startswith("RawMessages!")}
    assert {topics.EVENTS, topics.PLAN} <= raw_topics


def _cube_stl(half: float) -> str:
    corners = [(x, y, z) for x in (-half, half) for y in (-half, half) for z in (-half, half)]
    faces = [(0, 1, 3), (0, 3, 2), (4, 6, 7), (4, 7, 5), (0, 4, 5), (0, 5, 1), (2, 3, 7),
             (2, 7, 6), (0, 2, 6), (0, 6, 4), (1, 5, 7), (1, 7, 3)]
    lines = ["solid cube"]
    for face in faces:
        lines += ["facet normal 0 0 0", "outer loop"]
        lines += ["vertex %g %g %g" % corners[i] for i in face]
        lines += ["endloop", "endfacet"]
    return "\n".join(lines + ["endsolid cube", ""])


def test_mesh_collision_is_drawn_as_its_convex_hull(tmp_path):
    """A collision mesh (package:// reference, found in a model directory) becomes its convex
    hull: a TRIANGLE_LIST marker, and a polygon in the storyboard."""
    from visualization_msgs.msg import Marker

    from contact_planner import render

    package = tmp_path / "models" / "meshbot"
    (package / "meshes").mkdir(parents=True)
    (package / "urdf").mkdir()
    (package / "meshes" / "cube.stl").write_text(_cube_stl(0.1))
    (package / "urdf" / "bot.urdf").write_text(
        '<robot name="bot"><link name="base"><collision><origin xyz="0 0 0.5"/><geometry>'
        '<mesh filename="package://meshbot/meshes/cube.stl"/></geometry></collision></link>'
        '</robot>')
    visualizer = PostureVisualizer([tmp_path / "models"])
    result = {"entities": {"bot": {"kind": "fixed_robot", "model": "meshbot/urdf/bot.urdf",
                                   "base": {"position": [1, 2, 0], "quaternion": [0, 0, 0, 1]},
                                   "joints": {}}}, "contacts": []}
    scene = visualizer.scene(result)
    assert scene.warnings == []
    (shape,) = scene.shapes
    assert shape.type == "convex"
    vertices = shape.world_vertices()
    assert len(vertices) == 8
    assert np.allclose(vertices.min(axis=0), [0.9, 1.9, 0.4])
    assert np.allclose(vertices.max(axis=0), [1.1, 2.1, 0.6])
    array = visualizer.marker_array(result)
    (mesh,) = [m for m in array.markers if m.ns == "bot/collision"]
    assert mesh.type == Marker.TRIANGLE_LIST and len(mesh.points) == 36
    outline = render._outline(shape, "top")
    assert len(outline) == 4                                    # the square seen from above
