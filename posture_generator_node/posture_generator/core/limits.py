"""Problem-size limits and the static checks of a scenario's structure (no ROS, no Pinocchio).

Both services run these checks on every request before any model is built, so that a request
that is too large, or asks for a contact that can never be made, is refused cheaply and with a
message naming the field:

* :class:`Limits` -- the caps (node parameters of both nodes): JSON nesting depth, entities,
  links, joints, candidate contacts, collision pairs. Over a cap: ``PROBLEM_TOO_LARGE`` naming
  the quantity and the parameter (``REQUEST_TOO_LARGE`` for the nesting depth, which is checked
  while parsing, see service_core.parse_json_request).
* :func:`scan_scenario` -- a plain XML reading of every entity's URDF (the ModelLibrary resolves
  the model first, so path rules hold): links, joints, the rigid bodies they form, collision
  elements. Malformed URDF (not XML, no single root link, a joint naming a missing link, a
  link with two parents, a cycle, a DTD) is ``INVALID_MODEL``. Results are cached by content.
* :meth:`ScenarioShape.cannot_meet` -- the static contradiction check.

When two surfaces "cannot meet"
-------------------------------
A contact can be established only if the relative pose of its two surfaces can change, i.e. if
at least one degree of freedom lies on the kinematic path from one surface to the other. A
*rigid body* is a set of links joined by fixed joints (Pinocchio merges them into one body). A
body is *world-fixed* when nothing moves it: the root body of a ``fixed_robot`` or an
``environment`` entity. Two surfaces cannot meet when

1. they are on the same rigid body of one entity (e.g. both on a robot's base, or on two
   links joined by a fixed joint), or
2. both are on world-fixed bodies (e.g. two environment entities, or a table and the fixed
   base of a robot): nothing can bring them together, however far apart they are.

This is a necessary condition only: two surfaces with a joint between them may still be out of
reach of each other (that is for the solver to find: status ``infeasible``). A posture (a
SolvePosture ``contacts`` list, a plan's ``initial_posture`` / ``final_posture``) that contains
a contact whose surfaces cannot meet is contradictory: ``CONTRADICTORY_POSTURE``, naming the
contact's index in the list and both surfaces.
"""
from __future__ import annotations

import collections
import hashlib
import threading
import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass, field, fields

from . import errors
from .errors import RequestError

PROBLEM_TOO_LARGE = "PROBLEM_TOO_LARGE"
CONTRADICTORY_POSTURE = "CONTRADICTORY_POSTURE"

# SI units throughout: no position (m), angle (rad), force (N), weight, time (s) or count in a
# request is anywhere near this; far larger values only overflow the solver's arithmetic.
MAX_MAGNITUDE = 1.0e6

# m: pairs of collision elements that the link lengths keep farther apart than this in every
# configuration are not checked (System drops them when it loads the scenario, and the
# collision-pair count below leaves out those it can tell from the URDFs alone): the largest
# collision margin a request may set (the schemas' maximum of options.collision_margin and
# motion_options.collision_margin).
PRUNE_DISTANCE = 1.0

MOVABLE_JOINT_TYPES = {"revolute": 1, "continuous": 1, "prismatic": 1, "floating": 6,
                       "planar": 3}
JOINT_TYPES = set(MOVABLE_JOINT_TYPES) | {"fixed"}
WORLD_FIXED_KINDS = ("fixed_robot", "environment")


@dataclass(frozen=True)
class Limits:
    """Caps on one request (the defaults are the nodes' parameter defaults).

    max_json_depth: nesting depth of the request JSON; max_entities: entities of the scenario;
    max_links: URDF links of all entities; max_joints: movable joints of all entities (a
    floating entity's free-flyer counts as one); max_contacts: candidate contacts of the
    scenario; max_collision_pairs: pairs of collision elements the solver may have to check
    (an upper bound, before the pairs a posture's own contacts exclude).
    """

    max_json_depth: int = 32
    max_entities: int = 16
    max_links: int = 500
    max_joints: int = 200
    max_contacts: int = 100
    max_collision_pairs: int = 10000

    @classmethod
    def names(cls) -> list:
        return [f.name for f in fields(cls)]

    def as_dict(self) -> dict:
        return {name: getattr(self, name) for name in self.names()}


# --------------------------------------------------------------------------------------------
# One URDF
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ModelShape:
    """What the static checks need from one URDF."""

    name: str
    links: int
    root: str                       # the root link
    body_of: dict                   # link -> its rigid body (the body's first link)
    parent_body: dict               # body -> parent body across a movable joint (root: None)
    collisions: dict                # body -> number of <collision> elements
    movable_joints: int
    dofs: int
    # a bound of the distance from the root link's origin to any point of any collision
    # element, whatever the joints do (inf: a mesh, or a geometry this reading does not size)
    reach: float = float("inf")

    @property
    def root_body(self) -> str:
        return self.body_of[self.root]


def robot_xml(xml: str, field_name: str, kind: str):
    """The <robot> root element of a URDF or SRDF (`kind`), without DTDs or entities;
    RequestError(INVALID_MODEL, field_name, "not a valid <kind>: ...") otherwise."""
    head = xml[:4096].upper()
    if "<!DOCTYPE" in head or "<!ENTITY" in xml.upper():
        raise RequestError(errors.INVALID_MODEL, field_name,
                           f"not a valid {kind}: DTDs and entity declarations are not allowed")
    try:
        root = ElementTree.fromstring(xml)
    except ElementTree.ParseError as exc:
        raise RequestError(errors.INVALID_MODEL, field_name,
                           f"not a valid {kind}: not well-formed XML ({exc})") from None
    except (ValueError, RecursionError) as exc:
        raise RequestError(errors.INVALID_MODEL, field_name,
                           f"not a valid {kind}: {type(exc).__name__}") from None
    if root.tag != "robot":
        raise RequestError(errors.INVALID_MODEL, field_name,
                           f"not a valid {kind}: the root element is <{root.tag[:50]}>, "
                           "not <robot>")
    return root


def parse_urdf(xml: str, field_name: str, locked=frozenset()) -> ModelShape:
    """The shape of a URDF; RequestError(INVALID_MODEL, field_name, ...) when it is not one.

    Joints named in `locked` (the entity's locked_joints) count as fixed: the links they join
    form one rigid body."""
    if not isinstance(xml, str) or not xml.strip():
        raise RequestError(errors.INVALID_MODEL, field_name, "empty model: expected URDF XML")
    root = robot_xml(xml, field_name, "URDF")
    links: dict = {}
    for index, link in enumerate(root.findall("link")):
        name = link.get("name")
        if not name:
            raise RequestError(errors.INVALID_MODEL, field_name,
                               f"not a valid URDF: <link> number {index + 1} has no name")
        if name in links:
            raise RequestError(errors.INVALID_MODEL, field_name,
                               f"not a valid URDF: link {name[:100]!r} is defined twice")
        links[name] = len(link.findall("collision"))
    if not links:
        raise RequestError(errors.INVALID_MODEL, field_name, "not a valid URDF: no <link>")
    parent_of: dict = {}   # child link -> (parent link, movable?)
    joint_names: set = set()
    movable = dofs = 0
    for index, joint in enumerate(root.findall("joint")):
        name = joint.get("name") or f"#{index + 1}"
        kind = joint.get("type")
        where = f"not a valid URDF: joint {name[:100]!r}"
        if name in joint_names:
            raise RequestError(errors.INVALID_MODEL, field_name, f"{where} is defined twice")
        joint_names.add(name)
        if kind not in JOINT_TYPES:
            raise RequestError(errors.INVALID_MODEL, field_name,
                               f"{where} has type {str(kind)[:50]!r} (expected one of "
                               f"{', '.join(sorted(JOINT_TYPES))})")
        parent, child = joint.find("parent"), joint.find("child")
        parent = parent.get("link") if parent is not None else None
        child = child.get("link") if child is not None else None
        for role, link in (("parent", parent), ("child", child)):
            if link not in links:
                raise RequestError(errors.INVALID_MODEL, field_name,
                                   f"{where}: its {role} link {str(link)[:100]!r} is not a "
                                   "<link> of the model")
        if child in parent_of:
            raise RequestError(errors.INVALID_MODEL, field_name,
                               f"{where}: link {child[:100]!r} already has a parent joint")
        is_movable = kind != "fixed" and name not in locked
        parent_of[child] = (parent, is_movable)
        if is_movable:
            movable += 1
            dofs += MOVABLE_JOINT_TYPES[kind]
    roots = [name for name in links if name not in parent_of]
    if len(roots) != 1:
        detail = (f"{len(roots)} root links ({', '.join(r[:50] for r in roots[:5])}"
                  f"{', ...' if len(roots) > 5 else ''})" if roots else "no root link (a cycle)")
        raise RequestError(errors.INVALID_MODEL, field_name,
                           f"not a valid URDF: the links must form one tree, found {detail}")
    children = collections.defaultdict(list)
    for child, (parent, is_movable) in parent_of.items():
        children[parent].append((child, is_movable))
    body_of = {roots[0]: roots[0]}
    parent_body = {roots[0]: None}
    stack = [roots[0]]
    while stack:  # iterative: a deep chain cannot exhaust the recursion limit
        link = stack.pop()
        for child, is_movable in children[link]:
            if is_movable:
                body_of[child] = child
                parent_body[child] = body_of[link]
            else:
                body_of[child] = body_of[link]
            stack.append(child)
    if len(body_of) != len(links):
        raise RequestError(errors.INVALID_MODEL, field_name,
                           "not a valid URDF: the joints form a cycle")
    collisions = collections.Counter()
    for link, count in links.items():
        collisions[body_of[link]] += count
    return ModelShape(name=root.get("name") or "", links=len(links), root=roots[0],
                      body_of=body_of, parent_body=parent_body, collisions=dict(collisions),
                      movable_joints=movable, dofs=dofs, reach=_reach(root, roots[0]))


def _reach(root, root_link) -> float:
    """ModelShape.reach: along each chain from the root, the joint offsets (and prismatic
    travel) add up (triangle inequality), then each collision element's offset and radius."""
    try:
        joints = {}
        for joint in root.findall("joint"):
            length = _norm(_xyz(joint.find("origin")))
            if joint.get("type") == "prismatic":
                limit = joint.find("limit")
                length += max(abs(float(limit.get(k, "inf"))) for k in ("lower", "upper")) \
                    if limit is not None else float("inf")
            joints[joint.find("child").get("link")] = (joint.find("parent").get("link"), length)
        reach = 0.0
        for link in root.findall("link"):
            name, distance = link.get("name"), 0.0
            while name != root_link:
                name, length = joints[name]
                distance += length
            for collision in link.findall("collision"):
                reach = max(reach, distance + _norm(_xyz(collision.find("origin")))
                            + _radius(collision.find("geometry")))
        return reach
    except (AttributeError, KeyError, TypeError, ValueError):
        return float("inf")   # not read here: no claim


def _xyz(origin):
    return [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None
                               else "0 0 0").split()]


def _norm(values) -> float:
    return sum(v * v for v in values) ** 0.5


def _radius(geometry) -> float:
    """Bounding-sphere radius of a URDF <geometry> about its origin (inf for a mesh)."""
    box, cylinder, sphere = (geometry.find(k) for k in ("box", "cylinder", "sphere"))
    if box is not None:
        return _norm([float(v) for v in box.get("size").split()]) / 2
    if cylinder is not None:
        return _norm([float(cylinder.get("radius")), float(cylinder.get("length")) / 2])
    if sphere is not None:
        return float(sphere.get("radius"))
    return float("inf")


class _ShapeCache:
    """ModelShapes by URDF content (sha256) and locked joints, least recently used first out."""

    def __init__(self, size=64):
        self.size = size
        self._items: collections.OrderedDict = collections.OrderedDict()
        self._lock = threading.Lock()

    def get(self, xml: str, field_name: str, locked=frozenset()) -> ModelShape:
        key = (hashlib.sha256(xml.encode("utf-8", errors="surrogatepass")).hexdigest(),
               frozenset(locked))
        with self._lock:
            shape = self._items.get(key)
            if shape is not None:
                self._items.move_to_end(key)
                return shape
        shape = parse_urdf(xml, field_name, frozenset(locked))
        with self._lock:
            self._items[key] = shape
            while len(self._items) > self.size:
                self._items.popitem(last=False)
        return shape


_CACHE = _ShapeCache()


# --------------------------------------------------------------------------------------------
# A scenario
# --------------------------------------------------------------------------------------------
@dataclass
class ScenarioShape:
    """The static structure of a scenario: each entity's kind and ModelShape."""

    kinds: dict = field(default_factory=dict)       # entity -> kind
    models: dict = field(default_factory=dict)      # entity -> ModelShape
    bases: dict = field(default_factory=dict)       # world-fixed entity -> its base position
    prefix: str = ""                                # "system/" for an inline scenario

    # --- sizes ---------------------------------------------------------------------------------
    def links(self) -> int:
        return sum(m.links for m in self.models.values())

    def joints(self) -> int:
        """Movable joints; a floating entity's free-flyer counts as one."""
        return sum(model.movable_joints + (self.kinds[entity] not in WORLD_FIXED_KINDS)
                   for entity, model in self.models.items())

    def collision_pairs(self) -> int:
        """Pairs of collision elements the posture solver checks, before contact exclusions:
        not on one rigid body, not both world-fixed, not on two bodies of one entity joined by
        a single joint, not on two world-fixed entities out of each other's reach (the
        generator's rules in System.collision_pairs; an upper bound of its count)."""
        groups = []          # collision elements per group of mutually unchecked bodies
        world_fixed = 0
        adjacent = 0
        for entity, model in self.models.items():
            fixed_root = self.kinds[entity] in WORLD_FIXED_KINDS
            for body, count in model.collisions.items():
                if fixed_root and body == model.root_body:
                    world_fixed += count
                else:
                    groups.append(count)
                parent = model.parent_body.get(body)
                if parent is not None:
                    adjacent += count * model.collisions.get(parent, 0)
        groups.append(world_fixed)
        total = sum(groups)
        return (total * total - sum(n * n for n in groups)) // 2 - adjacent - self._apart()

    def _apart(self) -> int:
        """Pairs between two world-fixed entities whose reaches keep them PRUNE_DISTANCE apart
        (their root bodies' pairs with each other are not counted in the first place)."""
        fixed = [e for e in self.bases if self.kinds[e] in WORLD_FIXED_KINDS]
        apart = 0
        for index, a in enumerate(fixed):
            for b in fixed[index + 1:]:
                ma, mb = self.models[a], self.models[b]
                gap = _norm([x - y for x, y in zip(self.bases[a], self.bases[b])]) \
                    - ma.reach - mb.reach
                if gap >= PRUNE_DISTANCE:
                    na, nb = sum(ma.collisions.values()), sum(mb.collisions.values())
                    apart += na * nb - ma.collisions.get(ma.root_body, 0) * \
                        mb.collisions.get(mb.root_body, 0)
        return apart

    # --- bodies --------------------------------------------------------------------------------
    def body(self, surface: dict):
        """(entity, rigid body, world-fixed?) of a surface spec {entity, link, ...}."""
        entity, link = surface["entity"], surface["link"]
        model = self.models[entity]
        body = model.body_of[link]
        return entity, body, self.kinds[entity] in WORLD_FIXED_KINDS and body == model.root_body

    def cannot_meet(self, surfaces: dict, name_a: str, name_b: str):
        """Why surfaces `name_a` and `name_b` can never touch (see the module docstring), or
        None. The surfaces must exist and their links must have been checked."""
        ea, ba, fa = self.body(surfaces[name_a])
        eb, bb, fb = self.body(surfaces[name_b])
        if ea == eb and ba == bb:
            return (f"surfaces {name_a!r} and {name_b!r} are on the same rigid body "
                    f"({ea}/{ba}): no joint can move one against the other")
        if fa and fb:
            return (f"surfaces {name_a!r} ({self.kinds[ea]} {ea!r}) and {name_b!r} "
                    f"({self.kinds[eb]} {eb!r}) are both fixed in the world")
        return None

    # --- checks --------------------------------------------------------------------------------
    def check_size(self, limits: Limits) -> None:
        for quantity, value, limit, where in (
                ("links", self.links(), limits.max_links, "entities"),
                ("movable joints", self.joints(), limits.max_joints, "entities"),
                ("collision pairs", self.collision_pairs(), limits.max_collision_pairs,
                 "entities")):
            if value > limit:
                param = {"links": "max_links", "movable joints": "max_joints",
                         "collision pairs": "max_collision_pairs"}[quantity]
                raise RequestError(PROBLEM_TOO_LARGE, self.prefix + where,
                                   f"the scenario has {value} {quantity}, more than this node "
                                   f"accepts ({param} = {limit})")

    def check_surfaces(self, scenario: dict) -> None:
        """Every surface on a known entity and one of its links (UNKNOWN_ENTITY/UNKNOWN_LINK),
        every contact between known surfaces (UNKNOWN_SURFACE)."""
        surfaces = scenario.get("surfaces") or {}
        for name, surface in surfaces.items():
            entity = surface["entity"]
            where = f"{self.prefix}surfaces/{name}"
            if entity not in self.models:
                raise RequestError(errors.UNKNOWN_ENTITY, f"{where}/entity",
                                   f"unknown entity {entity!r} (known: "
                                   f"{', '.join(self.models)})")
            if surface["link"] not in self.models[entity].body_of:
                raise RequestError(errors.UNKNOWN_LINK, f"{where}/link",
                                   f"entity {entity!r} has no link {surface['link']!r}")
        for cid, contact in (scenario.get("contacts") or {}).items():
            for index, name in enumerate(contact["surfaces"]):
                if name not in surfaces:
                    raise RequestError(errors.UNKNOWN_SURFACE,
                                       f"{self.prefix}contacts/{cid}/surfaces/{index}",
                                       f"unknown surface {name!r}")

    def same_body_contacts(self, scenario: dict):
        """(contact id, reason) of candidate contacts whose surfaces share one rigid body."""
        surfaces = scenario.get("surfaces") or {}
        for cid, contact in (scenario.get("contacts") or {}).items():
            a, b = contact["surfaces"]
            ea, ba, _ = self.body(surfaces[a])
            eb, bb, _ = self.body(surfaces[b])
            if ea == eb and ba == bb:
                yield cid, self.cannot_meet(surfaces, a, b)

    def check_posture(self, scenario: dict, contact_ids, where: str) -> None:
        """CONTRADICTORY_POSTURE if a (known) contact of the posture joins surfaces that cannot
        meet; unknown ids are left to the caller's UNKNOWN_CONTACT check."""
        contacts = scenario.get("contacts") or {}
        surfaces = scenario.get("surfaces") or {}
        for index, cid in enumerate(contact_ids):
            contact = contacts.get(cid)
            if contact is None:
                continue
            a, b = contact["surfaces"]
            if a not in surfaces or b not in surfaces:
                continue
            reason = self.cannot_meet(surfaces, a, b)
            if reason:
                raise RequestError(CONTRADICTORY_POSTURE, f"{where}/{index}",
                                   f"contact {cid!r} can never be made: {reason}")


def check_values(request: dict, skip=()) -> None:
    """Every number of the request (an inline system included) within +-MAX_MAGNITUDE, and every
    ``quaternion`` of non-zero norm; else SCHEMA_VIOLATION naming the path. Top-level keys in
    `skip` are not looked at (the planner's budgets, which count up to 1e9). Run after the
    schema (which fixes the types and the quaternions' length)."""
    stack = [(v, k) for k, v in request.items() if k not in skip]
    while stack:
        item, where = stack.pop()
        if isinstance(item, bool):
            continue
        if isinstance(item, (int, float)):
            if abs(item) > MAX_MAGNITUDE:
                raise RequestError(errors.SCHEMA_VIOLATION, where,
                                   f"{item:g} is out of range: numbers in a request are at most "
                                   f"{MAX_MAGNITUDE:g} in magnitude (SI units)")
        elif isinstance(item, dict):
            for key, value in item.items():
                path = f"{where}/{key}"
                if key == "quaternion" and isinstance(value, list) and len(value) == 4 and \
                        all(isinstance(q, (int, float)) and not isinstance(q, bool)
                            for q in value) and sum(q * q for q in value) < 1e-12:
                    raise RequestError(errors.SCHEMA_VIOLATION, path,
                                       "a quaternion must have a non-zero norm")
                stack.append((value, path))
        elif isinstance(item, list):
            stack.extend((value, f"{where}/{index}") for index, value in enumerate(item))


def check_counts(scenario: dict, limits: Limits, prefix: str = "") -> None:
    """Caps that need no model: entities and candidate contacts (PROBLEM_TOO_LARGE)."""
    for key, limit, param in (("entities", limits.max_entities, "max_entities"),
                              ("contacts", limits.max_contacts, "max_contacts")):
        count = len(scenario.get(key) or {})
        if count > limit:
            raise RequestError(PROBLEM_TOO_LARGE, prefix + key,
                               f"the scenario has {count} {key}, more than this node accepts "
                               f"({param} = {limit})")


def scan_scenario(scenario: dict, library, limits: Limits, prefix: str = "") -> ScenarioShape:
    """Check counts, read every model and SRDF (through the library: path rules), check the
    sizes, the surfaces' entities and links and the contacts' surfaces; the ScenarioShape.

    Raises RequestError: PROBLEM_TOO_LARGE, PATH_NOT_ALLOWED, INVALID_MODEL, UNKNOWN_ENTITY,
    UNKNOWN_LINK, UNKNOWN_SURFACE.
    """
    check_counts(scenario, limits, prefix)
    shape = ScenarioShape(prefix=prefix)
    links = 0
    for name, entity in scenario["entities"].items():
        field_name = f"{prefix}entities/{name}/model"
        xml = _read_model(library, entity["model"], field_name)
        model = _CACHE.get(xml, field_name, frozenset(entity.get("locked_joints") or {}))
        links += model.links
        if links > limits.max_links:  # before reading further models
            raise RequestError(PROBLEM_TOO_LARGE, f"{prefix}entities",
                               f"the scenario has more than {limits.max_links} links, more than "
                               f"this node accepts (max_links = {limits.max_links})")
        if entity.get("srdf"):   # by the same path rules, and XML with a <robot> root
            where = f"{prefix}entities/{name}/srdf"
            robot_xml(library.read_model_file(entity["srdf"], where), where, "SRDF")
        shape.kinds[name] = entity["kind"]
        shape.models[name] = model
        if entity["kind"] in WORLD_FIXED_KINDS:
            shape.bases[name] = [float(v) for v in
                                 (entity.get("base") or {}).get("position", [0.0, 0.0, 0.0])]
    shape.check_size(limits)
    shape.check_surfaces(scenario)
    return shape


def _read_model(library, model, field_name) -> str:
    """The URDF text of a model through the library (its path rules); a file that cannot be
    read (a name too long for the file system, not UTF-8, ...) is INVALID_MODEL rather than an
    internal error."""
    try:
        return library.resolve_model(model, field_name)[1]
    except RequestError:
        raise
    except UnicodeDecodeError:
        raise RequestError(errors.INVALID_MODEL, field_name,
                           "not a valid URDF: the file is not UTF-8 text") from None
    except (OSError, ValueError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else type(exc).__name__
        raise RequestError(errors.INVALID_MODEL, field_name,
                           f"the model cannot be read ({reason})") from None

