"""An NLP of the posture's own size: which entities a posture moves, and the System it is solved in.

Entities whose configuration a posture solves for ("active"):
  * those a contact of the posture touches (and those a contact of the motion's start
    posture, `motion.from`, touches: a robot that breaks a contact moves away from it);
  * those that stand where the touched ones can reach: some collision item of theirs, where it
    stands, could come within the margin of a touched entity's item in some configuration of
    the posture (reach.py's link-length bounds; a free body's items through the contacts that
    hold it). They may have to make way, as they would in the whole NLP;
  * those that could not keep their configuration: a robot whose gravity torques there exceed
    an effort limit, a free body with a weight (nothing would hold it), a body already closer
    than the margin to another that no NLP moves.
Every other robot or free body ("idle") keeps its configuration from the request's initial
guess: no variables, its torques its gravity torques there, its collision items obstacles fixed
in the world. Nothing the posture does can come near it, so removing it from the NLP changes
nothing but its own torque term, which the whole NLP would have lowered by moving it to no
purpose (tests/unit/test_active_entities.py compares the two). An environment has no variables:
one that a contact touches belongs to the sub-system (its surfaces take part in the contact
rows), the others are obstacles.

The posture is solved in a sub-system: a System of the active entities alone, translated so that
its first entity with a fixed base stands at x = y = 0, the idle entities' collision items
added as obstacles (System.add_obstacles). Its NLP, kinematics, compiled derivatives and
collision pairs have the size of the posture, whatever else the scene holds, and the
sub-systems of two platforms of a row share one compiled model (compiled.model_spec names
nothing; the translation makes their models equal). Idle entities are computed each in a System
of its own (their placements, their gravity torques): a Pinocchio Data of the whole model holds
tensors of nv^3 numbers (55 MB for 8 platforms), which fixed mode never creates. The result is
the sub-system's, translated back, with the idle entities added (compose).

`options.idle_entities: "variables"` solves in the whole System instead, every entity's joints
variables (the formulation before issue 18, for comparisons).
"""
import collections

import numpy as np
import pinocchio as pin

from .constraints import PairDistances
from .reach import item_spheres, walk_to_anchor
from .spatial import se3_to_pose
from .system import FLOATING_KINDS, System

FIXED = "fixed"
VARIABLES = "variables"
IDLE_MODES = (FIXED, VARIABLES)
MAX_SUBSYSTEMS = 32            # sub-systems kept per System (least recently used first out)
# Idle entities at a configuration (IdleState) and idle pairs' verdicts (ActiveEntities) kept per
# System, the least recently used first out: a plan's idle entities keep their configuration
# from posture to posture, so each is computed about once per plan whatever the scene's size.
MAX_IDLE_STATES = 256
MAX_IDLE_VERDICTS = 1024
EQUILIBRIUM_TOLERANCE = 1e-9   # N, N m: a free body's gravity wrench that counts as none


class Placements:
    """World placements of a whole System's collision items (what PairDistances reads of a
    Kinematics): the world-fixed items' own, and those of the entities placed (IdleEntities);
    the others' are left at the origin and must not be read. states: per entity placed, the
    IdleState it was placed from."""

    def __init__(self, whole, like: "Placements | None" = None):
        """like: a Placements of the same System whose world-fixed items' placements to reuse."""
        if like is None:
            unknown = pin.SE3.Identity()
            self.geometry_placements = [g.placement if g.joint_id == 0 else unknown
                                        for g in whole.geometries]
        else:
            self.geometry_placements = list(like.geometry_placements)
        self.states: dict = {}


class SubSystem:
    """The System of some entities of a whole System, in the whole's coordinates translated by
    -offset, optionally with the others' collision items as obstacles."""

    def __init__(self, whole, entities, translate=True, obstacles=True):
        self.whole = whole
        self.entities = tuple(name for name in whole.entities if name in entities)
        self.offset = _offset(whole, self.entities) if translate else np.zeros(3)
        self.system = System(sub_scenario(whole.scenario, self.entities, self.offset),
                             whole.library)
        own = {(g.entity, g.link, g.index): i for i, g in enumerate(whole.geometries)}
        self.item_of = [own[(g.entity, g.link, g.index)] for g in self.system.geometries]
        self.obstacle_items = []
        if obstacles:
            points, bounds = item_spheres(whole)
            self.obstacle_items = [i for i, g in enumerate(whole.geometries)
                                   if g.entity not in self.entities]
            self.system.add_obstacles([whole.geometries[i] for i in self.obstacle_items],
                                      points[self.obstacle_items] - self.offset,
                                      bounds[self.obstacle_items], whole.exclusions)
            self.item_of += self.obstacle_items   # sub-system item index -> whole item index
        model, whole_model = self.system.model, whole.model
        self._joints = [(model.joints[j], whole_model.joints[whole_model.getJointId(model.names[j])])
                        for j in range(1, model.njoints)]
        # the whole's configuration entries to_sub reads (every entry of the sub-system's q)
        self.q_index = np.array([i for _, w in self._joints for i in range(w.idx_q, w.idx_q + w.nq)],
                                int)
        # the movable entities whose items are obstacles here, and where they were last placed
        self._obstacle_entities = sorted({whole.geometries[i].entity for i in self.obstacle_items
                                          if whole.geometries[i].joint_id})
        self._placed = None

    def to_sub(self, q_whole) -> np.ndarray:
        q = self.system.q_default.copy()
        for sub, whole in self._joints:
            q[sub.idx_q:sub.idx_q + sub.nq] = q_whole[whole.idx_q:whole.idx_q + whole.nq]
            if sub.nq == 7:   # a free flyer: its position is translated
                q[sub.idx_q:sub.idx_q + 3] -= self.offset
        return q

    def to_whole(self, q_sub, q_whole) -> np.ndarray:
        """q_whole with the sub-system's entities at q_sub."""
        q = q_whole.copy()
        for sub, whole in self._joints:
            q[whole.idx_q:whole.idx_q + whole.nq] = q_sub[sub.idx_q:sub.idx_q + sub.nq]
            if sub.nq == 7:
                q[whole.idx_q:whole.idx_q + 3] += self.offset
        return q

    def place_obstacles(self, placements: Placements):
        """Put the obstacles where the idle entities are (placements of the whole's items);
        nothing to do when they stand where they stood at the last call."""
        if not self.obstacle_items:
            return
        where = tuple(getattr(placements.states.get(name), "key", None)
                      for name in self._obstacle_entities)
        if None not in where and where == self._placed:
            return
        shift = pin.SE3(np.eye(3), -self.offset)
        self.system.place_obstacles([shift * placements.geometry_placements[i]
                                     for i in self.obstacle_items])
        self._placed = where if None not in where else None


class IdleState:
    """One entity at one configuration, as IdleEntities computes it: each part on first use,
    then kept (read-only: the arrays are not writeable, callers copy what they change)."""

    def __init__(self, sub: SubSystem, key: bytes, q_whole):
        self.sub, self.key = sub, key   # key: the entity's entries of the whole configuration
        self.q = sub.to_sub(q_whole)
        self.q.flags.writeable = False
        self._gravity = self._placements = self._report = None
        self.verdicts: dict = {}        # ActiveEntities' per-entity answers at this configuration

    @property
    def gravity(self) -> np.ndarray:
        """The entity's generalised gravity, on its own dofs (tangent order)."""
        if self._gravity is None:
            system = self.sub.system
            self._gravity = np.array(pin.computeGeneralizedGravity(system.model, system.data,
                                                                   self.q))
            self._gravity.flags.writeable = False
        return self._gravity

    @property
    def placements(self) -> list:
        """World placements of the entity's items (the alone System's order: sub.item_of)."""
        if self._placements is None:
            system = self.sub.system
            pin.forwardKinematics(system.model, system.data, self.q)
            pin.updateGeometryPlacements(system.model, system.data, system.geometry_model,
                                         system.geometry_data)
            self._placements = [pin.SE3(placement) for placement in system.geometry_data.oMg]
        return self._placements

    def report(self, name, entity) -> dict:
        """The entity as a posture result reports it (result.py's entities): a fresh dict."""
        if self._report is None:
            system = self.sub.system
            model = system.model
            q, gravity = self.q, self.gravity
            base = entity.base
            if entity.root_joint_id:
                idx = model.joints[system.entities[name].root_joint_id].idx_q
                base = pin.XYZQUATToSE3(q[idx:idx + 7])
            joints = system.entities[name].actuated_joints
            self._report = {
                "kind": entity.kind, "model": entity.model_label, "base": se3_to_pose(base),
                "joints": {short: float(q[model.joints[j].idx_q]) for short, j in joints},
                "torques": {short: float(gravity[model.joints[j].idx_v]) for short, j in joints}}
        report = self._report
        return {**report, "base": {key: list(value) for key, value in report["base"].items()},
                "joints": dict(report["joints"]), "torques": dict(report["torques"])}


class IdleEntities:
    """What the whole System needs of entities that are no variables, each computed in a System
    of its own: where their collision items are, their gravity torques. Kept per entity and
    configuration (IdleState, MAX_IDLE_STATES of them): the same numbers as computed anew."""

    def __init__(self, whole):
        self.whole = whole
        self._alone: dict = {}
        self._states: collections.OrderedDict = collections.OrderedDict()

    def alone(self, name) -> SubSystem:
        sub = self._alone.get(name)
        if sub is None:
            sub = self._alone[name] = SubSystem(self.whole, {name}, translate=False,
                                                obstacles=False)
        return sub

    def state(self, name, q_whole) -> IdleState:
        """The entity at q_whole (only its own entries of q_whole count)."""
        sub = self.alone(name)
        key = np.ascontiguousarray(q_whole[sub.q_index]).tobytes()
        state = self._states.get((name, key))
        if state is None:
            state = self._states[(name, key)] = IdleState(sub, key, q_whole)
            while len(self._states) > MAX_IDLE_STATES:
                self._states.popitem(last=False)
        else:
            self._states.move_to_end((name, key))
        return state

    def place(self, placements: Placements, names, q_whole):
        """Fill in the placements of the named entities' items at q_whole."""
        for name in names:
            state = self.state(name, q_whole)
            for index, placement in zip(state.sub.item_of, state.placements):
                placements.geometry_placements[index] = placement
            placements.states[name] = state

    def gravity(self, name, q_whole) -> np.ndarray:
        """The entity's generalised gravity at q_whole, on its own dofs (tangent order;
        read-only)."""
        return self.state(name, q_whole).gravity

    def report(self, name, q_whole) -> dict:
        """The entity as a posture result reports it (result.py's entities), at q_whole."""
        return self.state(name, q_whole).report(name, self.whole.entities[name])


class ActiveEntities:
    """Decides, per request, which entities of a System are variables (module docstring)."""

    def __init__(self, system, reach, idle: IdleEntities):
        """reach: the System's ReachBounds (reach.py)."""
        self.system, self.reach, self.idle = system, reach, idle
        self.movable = [name for name, e in system.entities.items()
                        if e.actuated_joints or e.root_joint_id]
        self._distances = PairDistances(system)
        self._spheres = item_spheres(system)
        model = system.model
        self._item_chains = [
            walk_to_anchor(model, g.joint_id, float(np.linalg.norm(g.placement.translation))
                           + g.radius)[0] if g.joint_id else {} for g in system.geometries]
        self._items_of = collections.defaultdict(list)   # entity -> its items' indices
        for index, item in enumerate(system.geometries):
            self._items_of[item.entity].append(index)
        self._radii = np.array([g.radius for g in system.geometries])
        self._world = Placements(system)     # the world-fixed items' placements, copied per call
        self._pair_groups: dict = {}         # margin -> pairs grouped by owners (_groups)
        self._verdicts: collections.OrderedDict = collections.OrderedDict()

    def of(self, contacts, q, margin, also_touched=()):
        """(active entity names, Placements with every idle entity's items placed)."""
        system = self.system
        touched = {s.entity for c in contacts for s in (c.a, c.b)} | set(also_touched)
        idle = [name for name in self.movable if name not in touched]
        placements = Placements(system, like=self._world)
        self.idle.place(placements, idle, q)
        active = touched | set(self._cannot_stay(idle, q))
        active |= self._in_reach([n for n in idle if n not in active], touched, contacts,
                                 placements, margin)
        active |= self._too_close([n for n in idle if n not in active], placements, margin)
        return frozenset(name for name in system.entities if name in active), placements

    def _cannot_stay(self, idle, q):
        """Idle entities whose gravity torques at q exceed an effort limit (robots) or are not
        zero (free bodies: nothing would hold them)."""
        out = []
        for name in idle:
            state = self.idle.state(name, q)
            verdict = state.verdicts.get("cannot_stay")
            if verdict is None:
                verdict = state.verdicts["cannot_stay"] = self._cannot_stay_at(name, state)
            if verdict:
                out.append(name)
        return out

    @staticmethod
    def _cannot_stay_at(name, state) -> bool:
        entity = state.sub.system.entities[name]
        model = state.sub.system.model
        gravity = state.gravity
        dofs = [model.joints[j].idx_v for _, j in entity.actuated_joints]
        effort = np.asarray(model.effortLimit, float)[dofs]
        if np.any(np.abs(gravity[dofs]) > effort):
            return True
        if entity.root_joint_id:
            idx = model.joints[entity.root_joint_id].idx_v
            return bool(np.any(np.abs(gravity[idx:idx + 6]) > EQUILIBRIUM_TOLERANCE))
        return False

    def _in_reach(self, idle, touched, contacts, placements, margin) -> set:
        """Idle entities some item of which, where it stands, a touched entity's item could
        come within the margin of (spheres around the fixed points their links hang from)."""
        if not idle:
            return set()
        spheres = self._touched_spheres(touched, contacts)
        if spheres is None:   # a touched free body that no contact anchors: it may go anywhere
            return set(idle)
        centres, radii = spheres
        if not len(radii):
            return set()
        # an idle entity's answer depends on its configuration, these spheres and the margin
        key = ("in_reach", centres.tobytes(), radii.tobytes(), margin)
        out = set()
        for name in idle:
            items = self._items_of.get(name)
            if not items:
                continue
            state = placements.states[name]
            verdict = state.verdicts.get(key)
            if verdict is None:
                where = np.array([placements.geometry_placements[i].translation for i in items])
                own = self._radii[items]
                gaps = (np.linalg.norm(where[:, None, :] - centres[None], axis=2)
                        - own[:, None] - radii[None])
                if len(state.verdicts) >= MAX_IDLE_VERDICTS:
                    state.verdicts.clear()
                verdict = state.verdicts[key] = bool(gaps.min() < margin)
            if verdict:
                out.add(name)
        return out

    def _touched_spheres(self, touched, contacts):
        """(centres, radii) that hold every item of the touched entities in every configuration
        of the posture; None when one of them is not bounded."""
        points, bounds = self._spheres
        centres, radii = [], []
        geometries = self.system.geometries
        for index in sorted(i for name in touched for i in self._items_of.get(name, ())):
            item = geometries[index]
            if np.isfinite(bounds[index]):
                centres.append(points[index])
                radii.append(bounds[index])
                continue
            best = self._through_contacts(index, item, contacts)
            if best is None:
                return None
            centres.append(best[1])
            radii.append(best[0])
        return np.array(centres).reshape(-1, 3), np.array(radii)

    def _through_contacts(self, index, item, contacts):
        """(bound, fixed point) for an item on a free body: the tightest chain from a fixed
        point of the world through one of the posture's contacts on that body to the item."""
        best = None
        for contact in contacts:
            for own, other in ((contact.a, contact.b), (contact.b, contact.a)):
                if own.entity != item.entity:
                    continue
                _, anchor = self.reach.bounds(other.name)
                chain, _ = self.reach.bounds(own.name)
                common = chain.keys() & self._item_chains[index].keys()
                if anchor is None or not common:
                    continue
                bound = anchor[3] + min(chain[j] + self._item_chains[index][j] for j in common)
                if best is None or bound < best[0]:
                    best = (bound, anchor[2])
        return best

    def _too_close(self, idle, placements, margin) -> set:
        """Idle entities in a pair that no NLP could move apart (both items idle or fixed in
        the world) and that is already closer than the margin."""
        idle = set(idle)
        if not idle:
            return set()
        geometries = self.system.geometries
        close = []
        for owners, pairs in self._groups(margin):
            if not all(owner is None or owner in idle for owner in owners):
                continue
            # the group's close pairs depend on its owners' configurations alone
            key = (owners, margin, tuple(placements.states[o].key for o in owners if o))
            found = self._verdicts.get(key)
            if found is None:
                found = self._verdicts[key] = self._distances.closer_than(placements, pairs,
                                                                          margin)
                while len(self._verdicts) > MAX_IDLE_VERDICTS:
                    self._verdicts.popitem(last=False)
            else:
                self._verdicts.move_to_end(key)
            close += found
        return {geometries[i].entity for pair in close for i in pair
                if geometries[i].entity in idle}

    def _groups(self, margin) -> list:
        """The System's pairs kept at this margin (collision_pairs), grouped by the entities
        that move their two items: [(owners, pairs)], an owner None for an item fixed in the
        world."""
        groups = self._pair_groups.get(margin)
        if groups is None:
            geometries = self.system.geometries
            by_owners: dict = {}
            for pair in self.system.collision_pairs([], margin):
                owners = tuple(sorted({geometries[i].entity if geometries[i].joint_id else None
                                       for i in pair}, key=str))
                by_owners.setdefault(owners, []).append(pair)
            groups = list(by_owners.items())
            if len(self._pair_groups) >= 8:   # requests with many margins: keep a few
                self._pair_groups.clear()
            self._pair_groups[margin] = groups
        return groups


class SubSystems:
    """SubSystem per set of active entities, the least recently used dropped beyond
    MAX_SUBSYSTEMS (each holds a small System; a row of K platforms uses about 2K)."""

    def __init__(self, whole, make_solver):
        self.whole, self._make_solver = whole, make_solver
        self._items: collections.OrderedDict = collections.OrderedDict()

    def get(self, entities: frozenset):
        """(SubSystem, its solver: make_solver(sub-system's System))."""
        item = self._items.get(entities)
        if item is None:
            sub = SubSystem(self.whole, entities)
            item = self._items[entities] = (sub, self._make_solver(sub.system))
            while len(self._items) > MAX_SUBSYSTEMS:
                self._items.popitem(last=False)
        self._items.move_to_end(entities)
        return item


def compose(result: dict, whole, sub: SubSystem, idle: IdleEntities, q_whole, goal) -> dict:
    """The whole System's result from the sub-system's: positions translated back, every entity
    reported in the whole's order (the idle ones at q_whole, their torques gravity's), the
    objective's terms and total over all of them. goal: the whole's (joint id, position)."""
    shift = sub.offset

    def back(position):
        return [float(v) + float(o) for v, o in zip(position, shift)]
    for entity in result["entities"].values():
        entity["base"]["position"] = back(entity["base"]["position"])
    for contact in result["contacts"]:
        for point in contact["points"]:
            point["position"] = back(point["position"])
    if result.get("goal") is not None:
        result["goal"]["position"] = back(result["goal"]["position"])
    result["entities"] = {name: result["entities"][name] if name in sub.entities
                          else idle.report(name, q_whole) for name in whole.entities}
    objective, weights = result["objective"], result["weights"]
    if goal is not None and result.get("goal") is None:   # the goal's object is idle
        name = next(n for n, e in whole.entities.items() if e.root_joint_id == goal[0])
        result["goal"] = {"object": name, "position": [float(v) for v in goal[1]]}
        where = np.asarray(result["entities"][name]["base"]["position"], float)
        objective["object_distance"] = float(np.sum((where - goal[1]) ** 2))
    objective["torque"] = float(sum(t * t for e in result["entities"].values()
                                    for t in e["torques"].values()))
    objective["total"] = float(sum(weights[k] * objective[k] for k in weights if k in objective))
    result["scenario"] = whole.name
    return result


def sub_scenario(scenario: dict, entities, offset) -> dict:
    """The scenario of some entities (their surfaces, the contacts between those surfaces, the
    collision exclusions among them), translated by -offset."""
    chosen = set(entities)
    surfaces = {name: spec for name, spec in (scenario.get("surfaces") or {}).items()
                if spec["entity"] in chosen}
    contacts = {cid: spec for cid, spec in (scenario.get("contacts") or {}).items()
                if all(s in surfaces for s in spec["surfaces"])}
    collision = dict(scenario.get("collision") or {})
    collision["exclude"] = [pair for pair in collision.get("exclude", [])
                            if all(str(item).partition("/")[0] in chosen for item in pair)]
    sub = {"name": f"{scenario.get('name', 'inline')}[{','.join(entities)}]",
           "entities": {name: _translated(spec, offset)
                        for name, spec in scenario["entities"].items() if name in chosen},
           "surfaces": surfaces, "contacts": contacts, "collision": collision}
    if "gravity" in scenario:
        sub["gravity"] = scenario["gravity"]
    return sub


def _translated(spec, offset):
    spec = dict(spec)
    base = dict(spec.get("base") or {})
    if "position" in base:
        base["position"] = [round(float(v) - float(o), 9)
                            for v, o in zip(base["position"], offset)]
    spec["base"] = base
    return spec


def _offset(whole, entities) -> np.ndarray:
    for name in entities:
        entity = whole.entities[name]
        if entity.kind not in FLOATING_KINDS:
            x, y, _ = entity.base.translation
            return np.array([round(float(x), 9), round(float(y), 9), 0.0])
    return np.zeros(3)
