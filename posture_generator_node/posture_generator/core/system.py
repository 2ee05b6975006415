"""A scenario turned into one Pinocchio model (all entities) plus surfaces, contacts and geometry.

Every entity becomes a subtree of one combined model: fixed robots and environments are mounted
on the universe at their base placement, objects and floating robots hang from a free-flyer joint.
One model means one call computes all static torques, and the free-flyer rows of those torques are
exactly the static equilibrium of the unactuated bodies. Names are prefixed "<entity>/".

Collision geometry: URDF `<cylinder>` becomes a capsule (docs/contracts.md), `<box>` and
`<sphere>` stay as they are, and a `<mesh>` (STL, DAE, OBJ, ... as Pinocchio loads them through
coal/assimp, with the URDF's `scale`) becomes its convex hull (coal, Qhull), cached per mesh file
(path, scale, modification time), so a scenario with many meshes, or many Systems of it, computes
each hull once per process. Every surface must lie on its link: its centre within
SURFACE_TOLERANCE of the link's collision geometry (INVALID_SCENARIO otherwise).
"""
import fnmatch
import os
import threading
from dataclasses import dataclass, field

import coal
import numpy as np
import pinocchio as pin

from . import errors
from .errors import RequestError
from .limits import PRUNE_DISTANCE   # pairs kept farther apart than this are not stored
from .reach import item_spheres
from .robot_model import lock_joints, srdf_disabled_pairs
from .spatial import pose_to_se3

KINDS = ("fixed_robot", "floating_robot", "object", "environment")
FLOATING_KINDS = ("floating_robot", "object")
# A surface's centre may be at most this far (m) from its link's collision geometry (or, for a
# link without geometry of its own, from that of the rigid body it is fixed to; for a body without
# any, from the link's origin).
SURFACE_TOLERANCE = 0.05

_MESH_LOADER = coal.CachedMeshLoader()  # meshes read once per process (keyed by file and scale)
_HULLS: dict = {}                       # (mesh path, scale, mtime, size) -> coal.Convex
_GEOMETRY_LOCK = threading.Lock()
CORNER_SIGNS = np.array([[1.0, 1.0], [-1.0, 1.0], [-1.0, -1.0], [1.0, -1.0]])


@dataclass
class Entity:
    name: str
    kind: str
    model_label: str
    base: pin.SE3
    joint_ids: list = field(default_factory=list)        # joints of the combined model
    actuated_joints: list = field(default_factory=list)  # (short name, joint id) of 1-dof joints
    root_joint_id: int = 0                               # free-flyer joint id, 0 if fixed
    mass: float = 0.0
    locked_joints: dict = field(default_factory=dict)    # short name -> value (not variables)


@dataclass
class Surface:
    name: str
    entity: str
    link: str
    placement: pin.SE3          # on the link
    half_extents: np.ndarray
    mu: float
    adhesion: float
    frame_id: int = -1          # operational frame in the combined model
    joint_id: int = 0           # body that carries it

    def __post_init__(self):
        # the rectangle's corners in the surface's own frame (4 x 3), where contact forces act
        hx, hy = self.half_extents
        self.corners = np.column_stack([CORNER_SIGNS[:, 0] * hx, CORNER_SIGNS[:, 1] * hy,
                                        np.zeros(4)])


@dataclass
class Contact:
    id: str
    a: Surface
    b: Surface
    mu: float
    adhesion: float


@dataclass
class GeometryItem:
    entity: str
    link: str
    index: int                  # index among the link's collision elements (URDF order)
    joint_id: int
    placement: pin.SE3          # in the joint frame
    shape: object               # coal shape (URDF cylinders become capsules)
    radius: float               # bounding sphere radius around the placement origin


class System:
    """What does not change between solves of one scenario (Pinocchio's Model side)."""

    def __init__(self, scenario: dict, library):
        self.scenario = scenario
        self.library = library   # where the models came from (sub-systems are built from it)
        self.name = scenario.get("name", "inline")
        self.entities: dict[str, Entity] = {}
        self.model = pin.Model()
        self.model.name = self.name
        geometry = pin.GeometryModel()
        self._entity_of_frame: dict[int, str] = {}
        self._srdf_exclusions: set = set()   # pairs of (entity, link) the entities' SRDFs disable
        for name, spec in scenario["entities"].items():
            geometry = self._append_entity(name, spec, library, geometry)
        # by name: appendModel puts the fixed frames of a new model before the others' movable ones
        self._entity_of_frame = {i: f.name.split("/", 1)[0] for i, f in enumerate(self.model.frames)
                                 if f.name.split("/", 1)[0] in self.entities}
        self.model.gravity = pin.Motion(np.concatenate(
            [np.asarray(scenario.get("gravity", [0.0, 0.0, -9.81]), float), np.zeros(3)]))
        # appendModel pairs every item with every other: unused (the pairs to check are ours,
        # below), and quadratic in the scene's size
        geometry.removeAllCollisionPairs()
        self.geometries = self._collision_items(geometry)
        # Pinocchio places all collision items at once (Kinematics), in self.geometries' order.
        self.geometry_model, self.geometry_data = geometry, pin.GeometryData(geometry)
        self.surfaces = {n: self._surface(n, s) for n, s in scenario.get("surfaces", {}).items()}
        self.contacts = {c: self._contact(c, s) for c, s in scenario.get("contacts", {}).items()}
        self._check_postures()
        self.collision = scenario.get("collision", {})
        self.margin = float(self.collision.get("margin", 0.01))
        # pairs never checked, as frozensets of two (entity, link)
        self.exclusions = self._parse_exclusions(self.collision.get("exclude", []))
        self.obstacles: list[int] = []   # items of other entities, fixed (add_obstacles)
        # What Kinematics places at each point: the System's own items (a GeometryModel without
        # the obstacles, once there are some), followed by the obstacles' world placements,
        # which no variable moves (place_obstacles sets them).
        self.kinematic_geometry = (geometry, self.geometry_data)
        self.obstacle_placements: list = []
        self._checked_pairs = self._pairs_to_check()
        # (i, k) -> coal.ComputeDistance, filled by PairDistances and shared by all of them (each
        # NLP, each result): a functor resolves the two shapes' types once instead of at every
        # call, 1.3x faster than coal.distance with the same numbers (its GJK starts from the
        # same default guess every time). Like `data`, not for concurrent solves of one System.
        self.distance_functors: dict = {}
        self.q_default = self._default_configuration()
        self.unactuated_dofs, self.actuated_dofs = self._dof_partition()
        self.effort = np.asarray(self.model.effortLimit, float)
        self._data = None
        self.support_mask = self._support_masks()
        self.dof_moves = self.support_mask[self._joint_of_dof()]
        self.deeper_dof = self._deeper_dofs()

    # --- building ------------------------------------------------------------------------------
    def _append_entity(self, name, spec, library, geometry):
        kind = spec["kind"]
        field_name = f"entities/{name}/model"
        label, xml, base_dir = library.resolve_model(spec["model"], field_name)
        try:
            if kind in FLOATING_KINDS:
                model = pin.buildModelFromXML(xml, pin.JointModelFreeFlyer())
            else:
                model = pin.buildModelFromXML(xml)
            with _GEOMETRY_LOCK:
                geom = pin.buildGeomFromUrdfString(
                    model, xml, pin.GeometryType.COLLISION,
                    package_dirs=[str(base_dir)] if base_dir else [], mesh_loader=_MESH_LOADER)
        except Exception as exc:  # pinocchio raises ValueError/RuntimeError on bad URDF
            raise RequestError(errors.INVALID_MODEL, field_name, f"not a valid URDF: {exc}")
        locked = {str(k): float(v) for k, v in (spec.get("locked_joints") or {}).items()}
        model, geom = lock_joints(model, geom, locked, f"entities/{name}/locked_joints")
        if kind in ("fixed_robot", "environment") and model.nv and kind == "environment":
            raise RequestError(errors.INVALID_MODEL, field_name,
                               "an environment model must have no movable joints")
        if spec.get("srdf"):
            links = {f.name for f in model.frames if f.type == pin.FrameType.BODY}
            xml = library.read_model_file(spec["srdf"], f"entities/{name}/srdf")
            self._srdf_exclusions.update(
                frozenset([(name, a), (name, b)])
                for a, b in srdf_disabled_pairs(xml, links, f"entities/{name}/srdf"))
        _prefix_names(model, geom, name)
        base = _pose(spec.get("base"), f"entities/{name}/base")
        mount = pin.SE3.Identity() if kind in FLOATING_KINDS else base
        first_new_joint = self.model.njoints
        self.model, geometry = pin.appendModel(self.model, model, geometry, geom, 0, mount)
        entity = Entity(name, kind, label, base,
                        joint_ids=list(range(first_new_joint, self.model.njoints)),
                        mass=float(sum(i.mass for i in model.inertias)), locked_joints=locked)
        for joint_id in entity.joint_ids:
            joint = self.model.joints[joint_id]
            short = self.model.names[joint_id].split("/", 1)[1]
            if joint.shortname() == "JointModelFreeFlyer":
                entity.root_joint_id = joint_id
            elif joint.nv == 1 and joint.nq == 1:
                entity.actuated_joints.append((short, joint_id))
            elif joint.nv == 1:  # continuous (cos, sin): no limits to bound the NLP with
                raise RequestError(errors.INVALID_MODEL, field_name,
                                   f"joint {short!r} is continuous ({joint.shortname()}): make "
                                   "it revolute with limits (e.g. -2 pi .. 2 pi)")
            else:
                raise RequestError(errors.INVALID_MODEL, field_name,
                                   f"joint {short!r} of type {joint.shortname()} is not supported")
        self.entities[name] = entity
        return geometry

    def _collision_items(self, geometry) -> list[GeometryItem]:
        items, per_link = [], {}
        for geom in geometry.geometryObjects:
            frame = self.model.frames[geom.parentFrame]
            entity, link = frame.name.split("/", 1)
            index = per_link.setdefault(frame.name, 0)
            per_link[frame.name] += 1
            shape = _as_collision_shape(geom.geometry, f"entities/{entity}/model",
                                        geom.meshPath, geom.meshScale)
            # a copy: geom.placement refers into the GeometryModel's storage, which
            # add_obstacles reallocates
            items.append(GeometryItem(entity, link, index, geom.parentJoint,
                                      pin.SE3(geom.placement), shape, _bounding_radius(shape)))
        return items

    def _surface(self, name, spec) -> Surface:
        where = f"surfaces/{name}"
        entity = spec["entity"]
        if entity not in self.entities:
            raise RequestError(errors.UNKNOWN_ENTITY, f"{where}/entity",
                               f"unknown entity {entity!r} (known: {', '.join(self.entities)})")
        link_frame = f"{entity}/{spec['link']}"
        if not self.model.existFrame(link_frame, pin.FrameType.BODY):
            links = sorted(f.name.split("/", 1)[1] for i, f in enumerate(self.model.frames)
                           if f.type == pin.FrameType.BODY and self._entity_of_frame.get(i) == entity)
            raise RequestError(errors.UNKNOWN_LINK, f"{where}/link",
                               f"entity {entity!r} has no link {spec['link']!r} "
                               f"(its links: {', '.join(links)})")
        link = self.model.frames[self.model.getFrameId(link_frame, pin.FrameType.BODY)]
        placement = _pose(spec.get("placement"), f"{where}/placement")
        self._check_on_link(name, entity, spec["link"], link, placement)
        half = np.asarray(spec["half_extents"], float)
        if half.shape != (2,) or np.any(half <= 0):
            raise RequestError(errors.SCHEMA_VIOLATION, f"{where}/half_extents",
                               "must be two positive numbers")
        surface = Surface(name, entity, spec["link"], placement, half, float(spec.get("mu", 0.5)),
                          float(spec.get("adhesion", 0.0)))
        surface.joint_id = link.parentJoint
        surface.frame_id = self.model.addFrame(pin.Frame(
            f"{entity}/surface/{name}", link.parentJoint, self.model.getFrameId(link_frame),
            link.placement * placement, pin.FrameType.OP_FRAME))
        return surface

    def _check_on_link(self, name, entity, link_name, link, placement):
        """The surface's centre must be within SURFACE_TOLERANCE of the geometry of its link's
        rigid body (the link and the links fixed to it: a gripper's palm and, with its joints
        locked, its fingers)."""
        centre = (link.placement * placement).translation  # in the carrying joint's frame
        own = [g for g in self.geometries if g.entity == entity and g.link == link_name]
        body = [g for g in self.geometries
                if g.entity == entity and g.joint_id == link.parentJoint]
        if body:
            point = coal.Sphere(1e-9)
            request, result = coal.DistanceRequest(), coal.DistanceResult()
            request.enable_signed_distance = True
            at = coal.Transform3s(np.eye(3), centre)
            distance = min(coal.distance(point, at, g.shape,
                                         coal.Transform3s(g.placement.rotation,
                                                          g.placement.translation),
                                         request, result) for g in body)
            what = (f"the collision geometry of link {link_name!r} and the links fixed to it"
                    if own else
                    f"the collision geometry of the rigid body link {link_name!r} belongs to")
        else:
            distance = float(np.linalg.norm(centre - link.placement.translation))
            what = f"the origin of link {link_name!r} (which has no collision geometry)"
        if distance > SURFACE_TOLERANCE:
            raise RequestError(errors.INVALID_SCENARIO, f"surfaces/{name}/placement",
                               f"surface {name!r} is off its link: its centre is "
                               f"{distance:.3f} m from {what}, more than "
                               f"{SURFACE_TOLERANCE} m (placement is in metres, in the link frame)")

    def _contact(self, contact_id, spec) -> Contact:
        names = spec["surfaces"]
        for index, name in enumerate(names):
            if name not in self.surfaces:
                raise RequestError(errors.UNKNOWN_SURFACE, f"contacts/{contact_id}/surfaces/{index}",
                                   f"unknown surface {name!r}")
        a, b = self.surfaces[names[0]], self.surfaces[names[1]]
        if a.joint_id == b.joint_id and a.entity == b.entity:
            raise RequestError(errors.INVALID_SCENARIO, f"contacts/{contact_id}",
                               "both surfaces are on the same rigid body")
        mu = float(spec.get("mu", min(a.mu, b.mu)))
        # a hand's grip holds an object, the same hand on a table only pushes: per contact
        return Contact(contact_id, a, b, mu, float(spec.get("adhesion", a.adhesion)))

    def _check_postures(self):
        for key in ("initial_posture", "final_posture"):
            for index, contact_id in enumerate(self.scenario.get(key, [])):
                if contact_id not in self.contacts:
                    raise RequestError(errors.UNKNOWN_CONTACT, f"{key}/{index}",
                                       f"unknown contact {contact_id!r}")
            self.check_posture(self.scenario.get(key, []), key)
        for contact_id in self.scenario.get("initial_locations") or {}:
            if contact_id not in self.scenario.get("initial_posture", []):
                raise RequestError(errors.UNKNOWN_CONTACT, f"initial_locations/{contact_id}",
                                   f"contact {contact_id!r} is not in the initial posture "
                                   f"{self.scenario.get('initial_posture', [])}")

    def check_posture(self, contact_ids, field_name="contacts"):
        """A posture uses each surface at most once and names known contacts."""
        used = {}
        for index, contact_id in enumerate(contact_ids):
            if contact_id not in self.contacts:
                raise RequestError(errors.UNKNOWN_CONTACT, f"{field_name}/{index}",
                                   f"unknown contact {contact_id!r} (known: {', '.join(self.contacts)})")
            for surface in (self.contacts[contact_id].a.name, self.contacts[contact_id].b.name):
                if surface in used:
                    raise RequestError(errors.SURFACE_REUSED, f"{field_name}/{index}",
                                       f"surface {surface!r} is used by both {used[surface]} and {contact_id}")
                used[surface] = contact_id

    def _parse_exclusions(self, pairs):
        """The scenario's collision.exclude pairs (links may be shell patterns: `gripper_*`)
        and the pairs the entities' SRDFs disable, as frozensets of two (entity, link)."""
        excluded = set(self._srdf_exclusions)
        for index, pair in enumerate(pairs):
            first, second = (self._matching_links(item, f"collision/exclude/{index}/{k}")
                             for k, item in enumerate(pair))
            excluded.update(frozenset([a, b]) for a in first for b in second if a != b)
        return excluded

    def _matching_links(self, item, field_name):
        """The (entity, link) of every link of an `entity/link-pattern` item."""
        entity, _, pattern = str(item).partition("/")
        if entity not in self.entities:
            raise RequestError(errors.UNKNOWN_ENTITY, field_name, f"unknown entity in {item!r}")
        links = sorted(f.name.split("/", 1)[1] for i, f in enumerate(self.model.frames)
                       if f.type == pin.FrameType.BODY and self._entity_of_frame.get(i) == entity)
        matched = [(entity, link) for link in links if fnmatch.fnmatchcase(link, pattern)]
        if not matched:
            raise RequestError(errors.UNKNOWN_LINK, field_name,
                               f"no link of entity {entity!r} matches {pattern!r} "
                               f"(its links: {', '.join(links)})")
        return matched

    def _default_configuration(self) -> np.ndarray:
        q = pin.neutral(self.model)
        for name, spec in self.scenario["entities"].items():
            entity = self.entities[name]
            if entity.root_joint_id:
                idx = self.model.joints[entity.root_joint_id].idx_q
                q[idx:idx + 7] = pin.SE3ToXYZQUAT(entity.base)
            initial = spec.get("initial_joints", {}) or {}
            set_joints(self, q, name, initial, f"entities/{name}/initial_joints")
        return clip_to_limits(self.model, q)

    def _dof_partition(self):
        unactuated, actuated = [], []
        for entity in self.entities.values():
            if entity.root_joint_id:
                idx = self.model.joints[entity.root_joint_id].idx_v
                unactuated.extend(range(idx, idx + 6))
            actuated.extend(self.model.joints[j].idx_v for _, j in entity.actuated_joints)
        return np.array(unactuated, int), np.array(actuated, int)

    def _support_masks(self) -> np.ndarray:
        """support_mask[j, k] is True when dof k moves joint j (k is on j's path to the root).
        dof_moves[i, k] is the same per dof: dof k moves the joint that owns dof i (the dofs of
        one joint move each other)."""
        mask = np.zeros((self.model.njoints, self.model.nv), bool)
        for joint_id in range(1, self.model.njoints):
            for ancestor in self.model.supports[joint_id]:
                if ancestor == 0:
                    continue
                joint = self.model.joints[ancestor]
                mask[joint_id, joint.idx_v:joint.idx_v + joint.nv] = True
        return mask

    def _joint_of_dof(self) -> np.ndarray:
        joint_of_dof = np.zeros(self.model.nv, int)
        for joint_id in range(1, self.model.njoints):
            joint = self.model.joints[joint_id]
            joint_of_dof[joint.idx_v:joint.idx_v + joint.nv] = joint_id
        return joint_of_dof

    def _deeper_dofs(self) -> np.ndarray:
        """[l, m]: of two dofs on one chain, the one further from the root (-1: other branches)."""
        moves, nv = self.dof_moves, self.model.nv
        rows, cols = np.meshgrid(np.arange(nv), np.arange(nv), indexing="ij")
        return np.where(moves[cols, rows], cols, np.where(moves[rows, cols], rows, -1))

    @property
    def data(self):
        """The model's Pinocchio Data, made on first use: it holds tensors of nv^3 numbers
        (55 MB for a row of 8 platforms), which a posture solved in a sub-system never needs of
        the whole System (core/active.py)."""
        if self._data is None:
            self._data = self.model.createData()
        return self._data

    # --- queries -------------------------------------------------------------------------------
    def entity_of_frame(self, frame_id: int) -> str:
        return self._entity_of_frame.get(frame_id, "")

    def collision_pairs(self, contacts: list[Contact], margin: float | None = None) -> list:
        """Pairs of geometry items that must keep the margin in a posture with these contacts:
        the scenario's checked pairs but those between two bodies in contact and, given a
        margin, those that the link lengths keep at least that far apart."""
        touching = {frozenset([_body_key(c.a), _body_key(c.b)]) for c in contacts}
        limit = np.inf if margin is None else margin
        return [pair for pair, bodies, gap in self._checked_pairs
                if bodies not in touching and gap < limit]

    def add_obstacles(self, items: list[GeometryItem], points, bounds, exclusions=()):
        """Collision items fixed in the world (other entities' bodies at a given configuration,
        placed in the world frame), checked against this System's own items from now on.
        points, bounds: per item a world point and a bound of the distance from it to any
        point of the item whatever its placement (its entity's reach.item_spheres), since the
        placements change with place_obstacles. exclusions: more pairs never checked, as
        `exclusions` holds them (the whole scenario's, naming the obstacles' entities)."""
        if self.obstacles:
            raise ValueError("a System's obstacles are added once")
        first = len(self.geometries)
        own = pin.GeometryModel()   # the own items, which Kinematics places at every point
        for geometry_object in self.geometry_model.geometryObjects:
            own.addGeometryObject(geometry_object)
        self.kinematic_geometry = (own, pin.GeometryData(own))
        self.exclusions = self.exclusions | set(exclusions)
        for item in items:
            obstacle = pin.GeometryObject(f"{item.entity}/{item.link}/obstacle{item.index}", 0, 0,
                                          pin.SE3(item.placement), item.shape)
            self.geometry_model.addGeometryObject(obstacle)
            self.geometries.append(GeometryItem(item.entity, item.link, item.index, 0,
                                                pin.SE3(item.placement), item.shape, item.radius))
        self.geometry_data = pin.GeometryData(self.geometry_model)
        self.obstacles = list(range(first, len(self.geometries)))
        self.obstacle_placements = [pin.SE3(self.geometries[i].placement) for i in self.obstacles]
        self._obstacle_spheres = (np.asarray(points, float).reshape(-1, 3),
                                  np.asarray(bounds, float))
        self._checked_pairs = self._pairs_to_check()

    def place_obstacles(self, placements):
        """New world placements of the obstacles (add_obstacles' order)."""
        for index, placement in zip(self.obstacles, placements):
            self.geometry_model.geometryObjects[index].placement = placement
            self.geometries[index].placement = placement
        # what pinocchio.updateGeometryPlacements gives an item on the universe: its placement
        self.obstacle_placements = [pin.SE3(self.geometries[i].placement) for i in self.obstacles]

    def _pairs_to_check(self) -> list:
        """(pair, its two bodies, a lower bound of their distance) for every pair of items the
        scenario's rules leave to check, whatever the contacts: not on one body, not both fixed
        to the world, not on two bodies of one entity joined by a single joint, not excluded by
        the scenario, and not kept PRUNE_DISTANCE apart by the link lengths (reach.py)."""
        points, bounds = item_spheres(self)
        if self.obstacles:
            points[self.obstacles], bounds[self.obstacles] = self._obstacle_spheres
        pairs, self.pairs_before_pruning = [], 0
        for i, gi in enumerate(self.geometries):
            for k in range(i + 1, len(self.geometries)):
                gk = self.geometries[k]
                if gi.joint_id == gk.joint_id or (gi.joint_id == 0 and gk.joint_id == 0):
                    continue
                if gi.entity == gk.entity and self._joint_distance(gi.joint_id, gk.joint_id) <= 1:
                    continue
                if frozenset([(gi.entity, gi.link), (gk.entity, gk.link)]) in self.exclusions:
                    continue
                self.pairs_before_pruning += 1
                gap = -np.inf
                if np.isfinite(bounds[i]) and np.isfinite(bounds[k]):
                    gap = float(np.linalg.norm(points[i] - points[k]) - bounds[i] - bounds[k])
                if gap >= PRUNE_DISTANCE:
                    continue
                pairs.append(((i, k), frozenset([_item_key(gi), _item_key(gk)]), gap))
        return pairs

    def _joint_distance(self, j1: int, j2: int) -> int:
        """Number of movable joints between two bodies of one entity (0 = same body)."""
        s1, s2 = list(self.model.supports[j1]), list(self.model.supports[j2])
        common = len([a for a, b in zip(s1, s2) if a == b])
        return (len(s1) - common) + (len(s2) - common)


def _body_key(surface: Surface):
    """A rigid body: its carrying joint, or for universe-fixed links the entity's fixed part."""
    return (surface.entity, 0) if surface.joint_id == 0 else ("", surface.joint_id)


def _item_key(item: GeometryItem):
    return (item.entity, 0) if item.joint_id == 0 else ("", item.joint_id)


def set_joints(system, q, entity_name, values: dict, field_name: str):
    entity = system.entities[entity_name]
    names = {short: j for short, j in entity.actuated_joints}
    for joint_name, value in values.items():
        if joint_name not in names:
            raise RequestError(errors.UNKNOWN_JOINT, f"{field_name}/{joint_name}",
                               f"entity {entity_name!r} has no actuated joint {joint_name!r}")
        q[system.model.joints[names[joint_name]].idx_q] = float(value)


def clip_to_limits(model, q):
    lower, upper = model.lowerPositionLimit, model.upperPositionLimit
    finite = (np.abs(lower) < 1e10) & (np.abs(upper) < 1e10)
    q = q.copy()
    q[finite] = np.clip(q[finite], lower[finite], upper[finite])
    return q


def _pose(pose, field_name):
    try:
        return pose_to_se3(pose)
    except ValueError as exc:
        raise RequestError(errors.SCHEMA_VIOLATION, field_name, str(exc))


def _prefix_names(model, geom, prefix):
    for joint_id in range(1, model.njoints):
        model.names[joint_id] = f"{prefix}/{model.names[joint_id]}"
    for frame_id in range(1, len(model.frames)):
        frame = model.frames[frame_id]
        frame.name = f"{prefix}/{frame.name}"
        model.frames[frame_id] = frame
    for geom_object in geom.geometryObjects:
        geom_object.name = f"{prefix}/{geom_object.name}"


def _as_collision_shape(shape, field_name, mesh_path="", mesh_scale=None):
    if isinstance(shape, coal.Cylinder):  # our convention: URDF cylinders are capsules
        return coal.Capsule(shape.radius, 2.0 * shape.halfLength)
    if isinstance(shape, (coal.Box, coal.Sphere, coal.Capsule, coal.Convex)):
        return shape
    if isinstance(shape, coal.BVHModelBase):
        return _convex_hull(shape, field_name, mesh_path, mesh_scale)
    raise RequestError(errors.INVALID_MODEL, field_name,
                       f"collision geometry {type(shape).__name__} is not supported")


def _convex_hull(mesh, field_name, mesh_path, mesh_scale):
    """The convex hull of a mesh (coal/Qhull), cached per (file, scale, modification time)."""
    key = None
    if mesh_path:
        try:
            stat = os.stat(mesh_path)
            scale = tuple(float(v) for v in np.asarray(mesh_scale, float).ravel())
            key = (str(mesh_path), scale, stat.st_mtime_ns, stat.st_size)
        except (OSError, TypeError, ValueError):
            key = None
    with _GEOMETRY_LOCK:
        hull = _HULLS.get(key) if key is not None else None
        if hull is None:
            if mesh.num_vertices < 4:
                raise RequestError(errors.INVALID_MODEL, field_name,
                                   f"mesh {mesh_path!r} has {mesh.num_vertices} vertices: "
                                   "no volume to collide with")
            try:
                mesh.buildConvexHull(True, "Qt")
            except Exception as exc:  # Qhull refuses flat or degenerate meshes
                raise RequestError(errors.INVALID_MODEL, field_name,
                                   f"no convex hull for mesh {mesh_path!r}: {exc}") from None
            hull = mesh.convex
            if key is not None:
                _HULLS[key] = hull
        return hull


def _bounding_radius(shape) -> float:
    if isinstance(shape, coal.Box):
        return float(np.linalg.norm(shape.halfSide))
    if isinstance(shape, coal.Sphere):
        return float(shape.radius)
    if isinstance(shape, coal.Capsule):
        return float(shape.radius + shape.halfLength)
    return float(np.max(np.linalg.norm(np.asarray(shape.points()), axis=1)))
