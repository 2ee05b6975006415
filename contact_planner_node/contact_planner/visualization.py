"""What a posture looks like: its collision geometry placed in the world, contacts and forces.

Two layers:

* :class:`PostureVisualizer.scene` (plain Python, Pinocchio, no rclpy): the posture result's
  entities, each link's collision primitives placed by forward kinematics (URDF ``<cylinder>`` =
  capsule, as everywhere in the suite), the contact patches, points and forces. ``render.py``
  draws it.
* :meth:`PostureVisualizer.marker_array` / :meth:`PostureVisualizer.joint_states`: the same as
  ROS messages (``visualization_msgs/MarkerArray``, ``sensor_msgs/JointState``, frame ``world``),
  for ``/contact_planner/markers`` and ``/contact_planner/joint_states``. The message classes
  are imported when these are called.

Markers of one posture (every array is self-contained, so posture k+1 replaces posture k):

==========================  ==========================================================  ====
namespace                   what                                                        type
==========================  ==========================================================  ====
(first marker)              DELETEALL: clears the previous posture's markers
``<entity>/collision``      every collision primitive of the entity's links: a box is   1
                            a CUBE, a capsule a CYLINDER and two SPHEREs, a sphere a    3, 2
                            SPHERE, a mesh its convex hull as a TRIANGLE_LIST; ids 0..  11
                            in URDF order (stable for a model)
``contacts/patches``        each contact's patch (surface A's rectangle), a thin CUBE   1
``contacts/points``         the contact points (4 per contact), SPHERE of 1.5 cm        2
``contacts/forces``         per point, the force A applies on B: ARROW from the point,  0
                            length = |f| * FORCE_SCALE_M_PER_N (0.01 m per N)
``contacts/labels``         the contact id next to its patch                            9
``goal``                    the object goal position (if the result has one), SPHERE    2
``caption``                 the caption given (e.g. "3: {C2}  transit (-C1)")           9
==========================  ==========================================================  ====

Colours: robots grey (pads dark, a pad in contact red), objects orange, environments light
grey (translucent), contact points red, forces green, goal translucent green.
"""
from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["PostureVisualizer", "Scene", "Shape", "ContactView", "FORCE_SCALE_M_PER_N",
           "default_model_dirs", "quaternion_to_matrix", "matrix_to_quaternion"]

FORCE_SCALE_M_PER_N = 0.01       # marker arrow length per newton of force (m/N)
POINT_DIAMETER_M = 0.015
FRAME_ID = "world"

ROBOT_KINDS = ("fixed_robot", "floating_robot")

COLORS = {
    "robot": (0.70, 0.72, 0.76, 1.0),
    "pad": (0.20, 0.20, 0.22, 1.0),
    "pad_active": (0.90, 0.10, 0.10, 1.0),
    "object": (1.00, 0.55, 0.00, 1.0),
    "environment": (0.82, 0.82, 0.80, 0.5),
    "patch": (0.90, 0.10, 0.10, 0.9),
    "point": (0.85, 0.00, 0.00, 1.0),
    "force": (0.05, 0.65, 0.15, 1.0),
    "goal": (0.10, 0.75, 0.20, 0.45),
    "text": (0.05, 0.05, 0.05, 1.0),
}


def default_model_dirs() -> list[str]:
    """``$CONTACT_PLANNING_ROOT/config``, else the checkout's ``config`` next to this package."""
    dirs = []
    root = os.environ.get("CONTACT_PLANNING_ROOT")
    if root:
        dirs.append(str(Path(root) / "config"))
    here = Path(__file__).resolve().parents[2] / "config"
    if here.is_dir() and str(here) not in dirs:
        dirs.append(str(here))
    return dirs


def quaternion_to_matrix(q) -> np.ndarray:
    """Rotation matrix of a quaternion [x, y, z, w] (normalized here)."""
    x, y, z, w = (float(v) for v in q)
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def matrix_to_quaternion(rotation) -> tuple[float, float, float, float]:
    """Quaternion [x, y, z, w] (w >= 0) of a rotation matrix."""
    m = np.asarray(rotation, float)
    trace = m[0, 0] + m[1, 1] + m[2, 2]
    if trace > 0:
        s = 2.0 * math.sqrt(trace + 1.0)
        w, x = 0.25 * s, (m[2, 1] - m[1, 2]) / s
        y, z = (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        w, x = (m[2, 1] - m[1, 2]) / s, 0.25 * s
        y, z = (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        w, x = (m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s
        y, z = 0.25 * s, (m[1, 2] + m[2, 1]) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        w, x = (m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s
        y, z = (m[1, 2] + m[2, 1]) / s, 0.25 * s
    q = np.array([x, y, z, w])
    q /= np.linalg.norm(q)
    if q[3] < 0:
        q = -q
    return tuple(float(v) for v in q)


def _pose_matrix(pose) -> tuple[np.ndarray, np.ndarray]:
    position = np.asarray((pose or {}).get("position") or [0.0, 0.0, 0.0], float)
    quaternion = (pose or {}).get("quaternion") or [0.0, 0.0, 0.0, 1.0]
    return quaternion_to_matrix(quaternion), position


@dataclass
class Shape:
    """One collision primitive in the world.

    ``type`` box: ``size`` = half extents (3); capsule: (radius, half length), axis = local z;
    sphere: (radius,); convex (a mesh's convex hull): (vertices (n, 3), triangles (m, 3)) in the
    shape's frame.
    """
    entity: str
    entity_kind: str
    link: str
    geometry: int               # index among the link's <collision> elements
    type: str
    rotation: np.ndarray
    position: np.ndarray
    size: tuple
    role: str = "robot"         # robot | pad | pad_active | object | environment

    def capsule_ends(self) -> tuple[np.ndarray, np.ndarray]:
        axis = self.rotation[:, 2] * self.size[1]
        return self.position - axis, self.position + axis

    def world_vertices(self) -> np.ndarray:
        """Convex: its hull's vertices in the world."""
        return self.position + np.asarray(self.size[0], float) @ self.rotation.T

    def box_corners(self) -> np.ndarray:
        h = np.asarray(self.size, float)
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)])
        return self.position + (signs * h) @ self.rotation.T


@dataclass
class ContactView:
    """A contact of the posture: A's patch in the world, its points and forces (A on B)."""
    id: str
    surface_a: str
    surface_b: str
    entity_a: str
    link_a: str
    entity_b: str
    link_b: str
    patch_rotation: np.ndarray      # A's surface frame in the world (normal = column 2)
    patch_center: np.ndarray
    half_extents: tuple
    points: np.ndarray              # (n, 3)
    normals: np.ndarray             # (n, 3)
    forces: np.ndarray              # (n, 3)

    def patch_corners(self) -> np.ndarray:
        hx, hy = self.half_extents
        local = np.array([[hx, hy, 0.0], [-hx, hy, 0.0], [-hx, -hy, 0.0], [hx, -hy, 0.0]])
        return self.patch_center + local @ self.patch_rotation.T

    @property
    def total_force(self) -> np.ndarray:
        return self.forces.sum(axis=0) if len(self.forces) else np.zeros(3)


@dataclass
class Scene:
    shapes: list = field(default_factory=list)
    contacts: list = field(default_factory=list)
    entity_kinds: dict = field(default_factory=dict)
    joints: dict = field(default_factory=dict)          # robot entity -> {joint: value}
    torques: dict = field(default_factory=dict)
    goal: dict | None = None                            # {"object": name, "position": [...]}
    warnings: list = field(default_factory=list)

    def bounds(self, kinds=("robot", "pad", "pad_active", "object")):
        """Axis-aligned bounds of the shapes of these roles, the contacts and the goal."""
        points = []
        for shape in self.shapes:
            if shape.role not in kinds:
                continue
            if shape.type == "box":
                points.extend(shape.box_corners())
            elif shape.type == "convex":
                points.extend(shape.world_vertices())
            elif shape.type == "capsule":
                r = shape.size[0]
                for end in shape.capsule_ends():
                    points.extend([end - r, end + r])
            else:
                r = shape.size[0]
                points.extend([shape.position - r, shape.position + r])
        for contact in self.contacts:
            points.extend(contact.points)
        if self.goal and self.goal.get("position"):
            points.append(np.asarray(self.goal["position"], float))
        if not points:
            return np.zeros(3), np.zeros(3)
        arr = np.asarray(points, float)
        return arr.min(axis=0), arr.max(axis=0)


def _convex_hull(shape) -> tuple:
    """(vertices (n, 3), triangles (m, 3)) of a mesh's (or convex's) convex hull, local frame."""
    import coal

    if isinstance(shape, coal.BVHModelBase):
        if shape.convex is None:
            shape.buildConvexHull(True, "Qt")
        shape = shape.convex
    vertices = np.asarray(shape.points(), float).reshape(-1, 3).copy()
    triangles = []
    for i in range(int(getattr(shape, "num_polygons", 0))):
        polygon = shape.polygons(i)
        corners = [int(polygon[k]) for k in range(polygon.size())]
        for k in range(1, len(corners) - 1):       # fan-triangulate polygons
            triangles.append((corners[0], corners[k], corners[k + 1]))
    return vertices, np.asarray(triangles, int).reshape(-1, 3)


class _LoadedModel:
    """A URDF's Pinocchio model and collision geometry (no free flyer: bases are placed here).

    ``package://<pkg>/...`` mesh references are looked up as ``<dir>/<pkg>/...`` in the model
    directories and the URDF's enclosing folders (relative references: next to the URDF)."""

    def __init__(self, path: Path, package_dirs=()):
        import coal
        import pinocchio as pin

        self.path = path
        self.lock = threading.Lock()   # placements() writes the shared Data
        self.model = pin.buildModelFromUrdf(str(path))
        dirs = [str(d) for d in package_dirs] + [str(p) for p in path.parents]
        self.geom = pin.buildGeomFromUrdf(self.model, str(path), pin.GeometryType.COLLISION,
                                          package_dirs=dirs)
        self.data = self.model.createData()
        self.gdata = pin.GeometryData(self.geom)
        self.items = []   # (link, index, kind, size)
        per_link: dict[str, int] = {}
        for obj in self.geom.geometryObjects:
            link = self.model.frames[obj.parentFrame].name
            index = per_link.get(link, 0)
            per_link[link] = index + 1
            shape = obj.geometry
            if isinstance(shape, coal.Box):
                item = ("box", tuple(float(v) for v in shape.halfSide))
            elif isinstance(shape, coal.Sphere):
                item = ("sphere", (float(shape.radius),))
            elif isinstance(shape, (coal.Cylinder, coal.Capsule)):  # cylinder = capsule
                item = ("capsule", (float(shape.radius), float(shape.halfLength)))
            elif isinstance(shape, (coal.BVHModelBase, coal.ConvexBase)):
                item = ("convex", _convex_hull(shape))  # a mesh is its convex hull (the core's)
            else:
                item = (None, ())
            self.items.append((link, index) + item)

    def placements(self, joints: dict):
        """Placements in the model's root frame (the entity's base is applied by the caller) of
        every collision geometry and every frame, for these joint values (copies)."""
        with self.lock:
            return self._placements(joints)

    def _placements(self, joints: dict):
        import pinocchio as pin

        q = pin.neutral(self.model)
        for name, value in (joints or {}).items():
            if not self.model.existJointName(name):
                continue
            joint = self.model.joints[self.model.getJointId(name)]
            if joint.nq == 1:
                q[joint.idx_q] = float(value)
            elif joint.nq == 2:  # continuous joint: (cos, sin)
                q[joint.idx_q:joint.idx_q + 2] = [math.cos(value), math.sin(value)]
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        pin.updateGeometryPlacements(self.model, self.data, self.geom, self.gdata)
        # Copies: the model (and its data) is shared by every entity that uses the same file.
        return ([m.copy() for m in self.gdata.oMg], [m.copy() for m in self.data.oMf])

    def link_placement(self, link: str, frames):
        if not self.model.existFrame(link):
            return None
        return frames[self.model.getFrameId(link)]


class PostureVisualizer:
    """Scenes and ROS visualization messages of posture results (models cached per file).

    Thread safe: one instance can serve every request of a node. A model path is resolved in the
    model directories (the same relative paths as in the scenario); an entity whose model is not
    found (or is inline) is left out, with a note in ``Scene.warnings``."""

    def __init__(self, model_dirs=None):
        self.model_dirs = [Path(d) for d in (model_dirs or default_model_dirs())]
        self._models: dict[Path, _LoadedModel] = {}
        self._lock = threading.Lock()

    # --- models --------------------------------------------------------------------------------
    def _model(self, model) -> _LoadedModel | None:
        if not isinstance(model, str) or not model:
            return None
        relative = Path(model)
        candidates = [relative] if relative.is_absolute() else [d / relative
                                                                for d in self.model_dirs]
        for candidate in candidates:
            if candidate.is_file():
                resolved = candidate.resolve()
                with self._lock:
                    loaded = self._models.get(resolved)
                    if loaded is None:
                        loaded = self._models[resolved] = _LoadedModel(resolved,
                                                                       self.model_dirs)
                return loaded
        return None

    # --- scene ---------------------------------------------------------------------------------
    def scene(self, result: dict) -> Scene:
        """The posture's primitives, contacts and forces in the world frame."""
        scene = Scene(goal=result.get("goal"))
        entities = result.get("entities") or {}
        contacts = result.get("contacts") or []
        active_links = {(s["entity"], s["link"])
                        for c in contacts for s in c.get("surfaces", [])[:1]
                        if "entity" in s and "link" in s}
        link_frames = {}
        for name, entity in entities.items():
            kind = entity.get("kind", "")
            scene.entity_kinds[name] = kind
            if kind in ROBOT_KINDS:
                scene.joints[name] = dict(entity.get("joints") or {})
                scene.torques[name] = dict(entity.get("torques") or {})
            loaded = self._model(entity.get("model"))
            if loaded is None:
                scene.warnings.append(f"{name}: model {entity.get('model')!r} not found in "
                                      + ", ".join(str(d) for d in self.model_dirs))
                continue
            base_rotation, base_position = _pose_matrix(entity.get("base"))
            geometry_placements, frames = loaded.placements(
                {**(entity.get("locked_joints") or {}), **(entity.get("joints") or {})})
            link_frames[name] = (loaded, frames, base_rotation, base_position)
            for (link, index, shape_type, size), placement in zip(loaded.items,
                                                                  geometry_placements):
                if shape_type is None:
                    scene.warnings.append(f"{name}/{link}: geometry {index} is not a box, "
                                          "sphere, capsule or mesh: not drawn")
                    continue
                rotation = base_rotation @ placement.rotation
                position = base_rotation @ placement.translation + base_position
                if kind == "object":
                    role = "object"
                elif kind == "environment":
                    role = "environment"
                elif (name, link) in active_links:
                    role = "pad_active"
                elif link.endswith("pad"):
                    role = "pad"
                else:
                    role = "robot"
                scene.shapes.append(Shape(name, kind, link, index, shape_type, rotation,
                                          position, size, role))
        for contact in contacts:
            view = self._contact_view(contact, link_frames)
            if view is not None:
                scene.contacts.append(view)
        return scene

    @staticmethod
    def _contact_view(contact: dict, link_frames: dict) -> ContactView | None:
        surfaces = contact.get("surfaces") or []
        if not surfaces:
            return None
        a = surfaces[0]
        b = surfaces[1] if len(surfaces) > 1 else {}
        points = contact.get("points") or []
        pts = np.array([p.get("position", [0, 0, 0]) for p in points], float).reshape(-1, 3)
        normals = np.array([p.get("normal", [0, 0, 1]) for p in points], float).reshape(-1, 3)
        forces = np.array([p.get("force", [0, 0, 0]) for p in points], float).reshape(-1, 3)
        rotation, center = np.eye(3), (pts.mean(axis=0) if len(pts) else np.zeros(3))
        frames = link_frames.get(a.get("entity"))
        if frames is not None:
            loaded, placements, base_rotation, base_position = frames
            link = loaded.link_placement(a.get("link", ""), placements)
            if link is not None:
                local_rotation, local_position = _pose_matrix(a.get("placement"))
                link_rotation = base_rotation @ link.rotation
                link_position = base_rotation @ link.translation + base_position
                rotation = link_rotation @ local_rotation
                center = link_rotation @ local_position + link_position
        half = tuple(float(v) for v in (a.get("half_extents") or [0.0, 0.0]))
        return ContactView(contact.get("id", "?"), a.get("name", ""), b.get("name", ""),
                           a.get("entity", ""), a.get("link", ""), b.get("entity", ""),
                           b.get("link", ""), rotation, center, half, pts, normals, forces)

    # --- ROS messages --------------------------------------------------------------------------
    def marker_array(self, result: dict, *, stamp=None, caption: str | None = None,
                     frame_id: str = FRAME_ID):
        """``visualization_msgs/MarkerArray`` of a posture result (see the module doc)."""
        from visualization_msgs.msg import Marker, MarkerArray

        scene = self.scene(result)
        header_stamp = _stamp(stamp)
        array = MarkerArray()
        clear = Marker()
        clear.header.frame_id = frame_id
        clear.header.stamp = header_stamp
        clear.action = Marker.DELETEALL
        array.markers.append(clear)

        def marker(ns, mid, mtype, color, position=(0, 0, 0), rotation=None, scale=(1, 1, 1)):
            m = Marker()
            m.header.frame_id = frame_id
            m.header.stamp = header_stamp
            m.ns, m.id, m.type, m.action = ns, mid, mtype, Marker.ADD
            m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in position)
            qx, qy, qz, qw = matrix_to_quaternion(rotation if rotation is not None else np.eye(3))
            m.pose.orientation.x, m.pose.orientation.y = qx, qy
            m.pose.orientation.z, m.pose.orientation.w = qz, qw
            m.scale.x, m.scale.y, m.scale.z = (float(v) for v in scale)
            m.color.r, m.color.g, m.color.b, m.color.a = (float(v) for v in color)
            array.markers.append(m)
            return m

        next_id: dict[str, int] = {}

        def new_id(ns):
            value = next_id.get(ns, 0)
            next_id[ns] = value + 1
            return value

        for shape in scene.shapes:
            ns = f"{shape.entity}/collision"
            color = COLORS[shape.role]
            if shape.type == "box":
                marker(ns, new_id(ns), Marker.CUBE, color, shape.position, shape.rotation,
                       [2 * v for v in shape.size])
            elif shape.type == "sphere":
                d = 2 * shape.size[0]
                marker(ns, new_id(ns), Marker.SPHERE, color, shape.position, None, (d, d, d))
            elif shape.type == "convex":
                m = marker(ns, new_id(ns), Marker.TRIANGLE_LIST, color, shape.position,
                           shape.rotation, (1.0, 1.0, 1.0))
                vertices, triangles = shape.size
                m.points = [_point(vertices[i]) for i in triangles.reshape(-1)]
            else:
                radius, half_length = shape.size
                d = 2 * radius
                marker(ns, new_id(ns), Marker.CYLINDER, color, shape.position, shape.rotation,
                       (d, d, 2 * half_length))
                for end in shape.capsule_ends():
                    marker(ns, new_id(ns), Marker.SPHERE, color, end, None, (d, d, d))
        for contact in scene.contacts:
            hx, hy = contact.half_extents
            marker("contacts/patches", new_id("contacts/patches"), Marker.CUBE, COLORS["patch"],
                   contact.patch_center, contact.patch_rotation,
                   (max(2 * hx, 1e-3), max(2 * hy, 1e-3), 0.002))
            for point, force in zip(contact.points, contact.forces):
                d = POINT_DIAMETER_M
                marker("contacts/points", new_id("contacts/points"), Marker.SPHERE,
                       COLORS["point"], point, None, (d, d, d))
                m = marker("contacts/forces", new_id("contacts/forces"), Marker.ARROW,
                           COLORS["force"], scale=(0.006, 0.012, 0.015))
                m.points = [_point(point), _point(point + force * FORCE_SCALE_M_PER_N)]
            label = marker("contacts/labels", new_id("contacts/labels"),
                           Marker.TEXT_VIEW_FACING, COLORS["text"],
                           contact.patch_center + contact.patch_rotation[:, 2] * 0.08,
                           None, (0.0, 0.0, 0.06))
            label.text = contact.id
        if scene.goal and scene.goal.get("position"):
            marker("goal", 0, Marker.SPHERE, COLORS["goal"], scene.goal["position"], None,
                   (0.06, 0.06, 0.06))
        if caption:
            low, high = scene.bounds()
            position = ((low[0] + high[0]) / 2, (low[1] + high[1]) / 2, high[2] + 0.25)
            text = marker("caption", 0, Marker.TEXT_VIEW_FACING, COLORS["text"], position,
                          None, (0.0, 0.0, 0.1))
            text.text = caption
        return array

    @staticmethod
    def restamped(markers, states: list, *, stamp, caption: str):
        """A drawing made by marker_array (with a caption) and joint_states, again: the same
        posture at a new time under a new caption, without building its markers anew (10 ms
        for a two-platform scene). Changes the messages in place; None if there is no caption
        marker to change."""
        captions = [m for m in markers.markers if m.ns == "caption"]
        if len(captions) != 1:
            return None
        header_stamp = _stamp(stamp)
        for message in markers.markers:
            message.header.stamp = header_stamp
        captions[0].text = caption
        for state in states:
            state.header.stamp = header_stamp
        return markers, states

    def joint_states(self, result: dict, *, stamp=None) -> list:
        """One ``sensor_msgs/JointState`` per robot entity: names ``<entity>/<joint>``,
        positions, and efforts = the posture's static joint torques; locked joints (the
        scenario's locked_joints) follow with their positions and an effort of NaN (not
        computed), so that a robot_state_publisher gets every joint of the URDF."""
        from sensor_msgs.msg import JointState

        messages = []
        for name, entity in (result.get("entities") or {}).items():
            if entity.get("kind") not in ROBOT_KINDS:
                continue
            joints = entity.get("joints") or {}
            torques = entity.get("torques") or {}
            msg = JointState()
            msg.header.stamp = _stamp(stamp)
            msg.header.frame_id = FRAME_ID
            locked = entity.get("locked_joints") or {}
            msg.name = [f"{name}/{j}" for j in (*joints, *locked)]
            msg.position = [float(v) for v in (*joints.values(), *locked.values())]
            if joints and all(j in torques for j in joints):
                msg.effort = [float(torques[j]) for j in joints] + [math.nan] * len(locked)
            messages.append(msg)
        return messages


def _point(p):
    from geometry_msgs.msg import Point

    return Point(x=float(p[0]), y=float(p[1]), z=float(p[2]))


def _stamp(stamp):
    from builtin_interfaces.msg import Time

    if stamp is None:
        return Time()
    if isinstance(stamp, Time):
        return stamp
    if hasattr(stamp, "to_msg"):
        return stamp.to_msg()
    sec, nanosec = divmod(int(stamp), 1_000_000_000)
    return Time(sec=sec, nanosec=nanosec)
