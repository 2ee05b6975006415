"""Hypothesis strategies of malformed and adversarial requests (the fuzz tests' input).

Each strategy yields the request *text* (what goes into problem_json / request_json), drawn
from a weighted mix:

* random JSON structures (any types, NaN/Infinity tokens, huge and tiny numbers, long strings);
* valid requests with one to three mutations at random places: a value replaced by random JSON,
  a key deleted or added, a number made NaN / infinite / 1e400 / negative / enormous, a string
  made long or turned into a path escape, a value wrapped in deep nesting, a list turned into an
  object and back, an item duplicated;
* valid requests with schema-valid but semantically wrong changes (unknown, empty or repeated
  contact ids, unknown entities, links, joints and surfaces, surfaces used twice, contacts on
  one body, entity kinds swapped, models replaced by path escapes or broken inline URDF), so
  that the checks after the schema are exercised too;
* raw text (random characters, valid JSON cut short, trailing garbage);
* deep nesting (up to far beyond the recursion limit of a JSON parser);
* payloads over the size limit (rare: they are large);
* the valid requests themselves (rare; they carry tiny time limits and budgets, and the fuzzed
  nodes clamp whatever a mutation asks).
"""
from __future__ import annotations

import copy
import json

from hypothesis import strategies as st

# characters a ROS string can carry (UTF-8, no NUL), which is what a client can send
TEXT = st.text(alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
               max_size=40)

SPECIAL_NUMBERS = [float("nan"), float("inf"), float("-inf"), 1e308, -1e308, 1e-320, 0.0, -0.0,
                   2 ** 63, -(2 ** 63) - 1, 10 ** 400, -(10 ** 400), 2 ** 31, -1, 1e300,
                   1e6, -1e6, 999999.5, 1e6 + 1, 1e-300]
ESCAPES = ["../../etc/passwd", "/etc/passwd", "file:///etc/passwd", "package://x/../../etc/passwd",
           "package://example-robot-data/../../../etc/shadow", "~/.ssh/id_rsa",
           "robots/../../../../etc/hostname", "\\\\server\\share", "C:\\Windows\\win.ini",
           "http://example.com/robot.urdf", "%2e%2e/%2e%2e/etc/passwd"]
INLINE_MODELS = [
    {"urdf": "<robot"}, {"urdf": "<robot name='x'/>"}, {"urdf": ""}, {"urdf": "not xml at all"},
    {"urdf": "<robot name='r'><link name='a'/><link name='a'/></robot>"},
    {"urdf": "<robot name='r'><link name='a'><collision><geometry><mesh filename="
             "'file:///etc/passwd'/></geometry></collision></link></robot>"},
    {"urdf": '<!DOCTYPE r [<!ENTITY e "x">]><robot name="&e;"><link name="a"/></robot>'},
    {"urdf": "<robot name='r'><link name='a'/><joint name='j' type='revolute'><parent link='a'/>"
             "<child link='a'/></joint></robot>"},
    {"urdf": "<robot name='r'><link name='a'/><joint name='j' type='screw'><parent link='a'/>"
             "<child link='b'/></joint><link name='b'/></robot>"},
]

json_leaves = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2 ** 70), max_value=2 ** 70),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from(SPECIAL_NUMBERS), TEXT,
    st.sampled_from(ESCAPES))
json_values = st.recursive(
    json_leaves,
    lambda children: st.one_of(st.lists(children, max_size=5),
                               st.dictionaries(TEXT, children, max_size=5)),
    max_leaves=25)


def dumps(value) -> str:
    return json.dumps(value, allow_nan=True)


def _paths(value, path=()):
    """Every path (tuple of keys/indices) into value, the root included."""
    yield path
    if isinstance(value, dict):
        for key, item in value.items():
            yield from _paths(item, path + (key,))
    elif isinstance(value, list):
        for index, item in enumerate(value):
            yield from _paths(item, path + (index,))


def _get(value, path):
    for key in path:
        value = value[key]
    return value


def _set(value, path, new):
    if not path:
        return new
    parent = _get(value, path[:-1])
    parent[path[-1]] = new
    return value


def _delete(value, path):
    if not path:
        return {}
    parent = _get(value, path[:-1])
    del parent[path[-1]]
    return value


@st.composite
def _mutation(draw, value):
    paths = list(_paths(value))
    path = draw(st.sampled_from(paths))
    current = _get(value, path)
    op = draw(st.sampled_from(["replace", "delete", "add_key", "number", "string", "nest",
                               "retype", "duplicate", "escape", "model", "long_string"]))
    if op == "replace":
        return _set(value, path, draw(json_values))
    if op == "delete":
        return _delete(value, path) if path else {}
    if op == "add_key" and isinstance(current, dict):
        current[draw(TEXT)] = draw(json_values)
        return value
    if op == "number":
        return _set(value, path, draw(st.sampled_from(SPECIAL_NUMBERS)))
    if op == "string":
        return _set(value, path, draw(TEXT))
    if op == "long_string":
        return _set(value, path, "x" * draw(st.integers(1000, 100_000)))
    if op == "nest":
        depth = draw(st.integers(2, 120))
        nested = current
        for _ in range(depth):
            nested = [nested] if draw(st.booleans()) else {"k": nested}
        return _set(value, path, nested)
    if op == "retype":
        if isinstance(current, list):
            return _set(value, path, {str(i): v for i, v in enumerate(current)})
        if isinstance(current, dict):
            return _set(value, path, list(current.values()))
        return _set(value, path, [current])
    if op == "duplicate" and isinstance(current, list) and current:
        current.append(copy.deepcopy(current[0]))
        return value
    if op == "escape":
        return _set(value, path, draw(st.sampled_from(ESCAPES)))
    if op == "model":
        return _set(value, path, copy.deepcopy(draw(st.sampled_from(INLINE_MODELS))))
    return _set(value, path, draw(json_values))


@st.composite
def mutated(draw, bases):
    value = copy.deepcopy(draw(st.sampled_from(bases)))
    for _ in range(draw(st.integers(1, 3))):
        value = draw(_mutation(value))
    return dumps(value)


NAMES = ["C1", "C2", "C3", "C4", "C9", "c1", "left_pad", "stick", "platform", "platform1",
         "floor", "ghost", "base", "left_link7", "stick_top_a", "right_pad", "x" * 150]
KINDS = ["fixed_robot", "floating_robot", "object", "environment"]


@st.composite
def _semantic(draw, value):
    """One schema-preserving change at a place that matters."""
    names = st.sampled_from(NAMES)
    ids = st.lists(names, max_size=4)
    system = value.get("system") if isinstance(value.get("system"), dict) else None
    ops = ["contacts", "scenario", "goal", "guess", "locations", "postures", "budgets"]
    if system is not None:
        ops += ["model", "surface", "contact", "kind", "same_body"] * 2
    op = draw(st.sampled_from(ops))
    if op == "contacts":
        value["contacts" if "contacts" in value else "final_posture"] = draw(ids)
    elif op == "scenario" and "scenario" in value:
        value["scenario"] = draw(st.sampled_from(["seed_s1_one_platform", "seed_s3_swapped",
                                                  "biped_standing", "nope", "evil"] + ESCAPES))
    elif op == "goal":
        value["goal"] = {"object": draw(names),
                         "position": [draw(st.floats(-5, 5)) for _ in range(3)]}
    elif op == "guess" and "contacts" in value:
        value["initial_guess"] = {draw(names): {"joints": {draw(names): draw(st.floats(-3, 3))}}}
    elif op == "locations" and "contacts" in value:
        value["fixed_locations"] = {draw(names).replace("_", "") or "C1":
                                    {"x": 0.0, "y": 0.0, "theta": draw(st.floats(-10, 10))}}
    elif op == "postures" and "contacts" not in value:
        value[draw(st.sampled_from(["initial_posture", "final_posture"]))] = draw(
            st.lists(names, max_size=3, unique=True))
    elif op == "budgets" and "contacts" not in value:
        value["budgets"] = {"max_nodes": draw(st.integers(0, 3)),
                            "max_postures": draw(st.integers(0, 3))}
    elif op == "model":
        entity = draw(st.sampled_from(sorted(system["entities"])))
        system["entities"][entity]["model"] = copy.deepcopy(draw(st.sampled_from(
            INLINE_MODELS + ESCAPES + ["robots/biped.urdf", "objects/stick.urdf"])))
    elif op == "surface":
        surface = draw(st.sampled_from(sorted(system["surfaces"])))
        key = draw(st.sampled_from(["entity", "link"]))
        system["surfaces"][surface][key] = draw(names)
    elif op == "contact":
        contact = draw(st.sampled_from(sorted(system["contacts"])))
        system["contacts"][contact]["surfaces"] = [draw(names), draw(names)]
    elif op == "kind":
        entity = draw(st.sampled_from(sorted(system["entities"])))
        system["entities"][entity]["kind"] = draw(st.sampled_from(KINDS))
    elif op == "same_body":
        surfaces = sorted(system["surfaces"])
        system["contacts"][draw(names).replace("_", "") or "C7"] = {
            "surfaces": [draw(st.sampled_from(surfaces)), draw(st.sampled_from(surfaces))]}
    return value


@st.composite
def semantic(draw, bases):
    value = copy.deepcopy(draw(st.sampled_from(bases)))
    for _ in range(draw(st.integers(1, 2))):
        value = draw(_semantic(value))
    return dumps(value)


@st.composite
def raw_text(draw, bases):
    kind = draw(st.sampled_from(["random", "truncated", "garbage", "empty"]))
    if kind == "random":
        return draw(st.text(alphabet=st.characters(blacklist_categories=("Cs",),
                                                   blacklist_characters="\x00"), max_size=300))
    if kind == "empty":
        return draw(st.sampled_from(["", " ", "\n\t", "null", "0", "[]", '""', "true"]))
    text = dumps(draw(st.sampled_from(bases)))
    if kind == "truncated":
        return text[:draw(st.integers(0, max(0, len(text) - 1)))]
    return text + draw(st.sampled_from(["}", "]", ",", " x", "{}", "\u2028", "//c"]))


@st.composite
def deep_nesting(draw):
    depth = draw(st.sampled_from([33, 50, 200, 999, 1000, 5000, 100_000]))
    if draw(st.booleans()):
        return "[" * depth + "]" * depth
    return '{"a":' * depth + "1" + "}" * depth


@st.composite
def oversize(draw, bases, limit_bytes):
    base = dumps(draw(st.sampled_from(bases)))
    return base + " " * (limit_bytes + 1 - len(base.encode()) + draw(st.integers(0, 1000)))


def requests(bases, limit_bytes):
    """The weighted mix of request texts (see the module docstring)."""
    return st.integers(0, 99).flatmap(lambda k: (
        json_values.map(dumps) if k < 20 else
        mutated(bases) if k < 55 else
        semantic(bases) if k < 80 else
        raw_text(bases) if k < 90 else
        deep_nesting() if k < 95 else
        oversize(bases, limit_bytes) if k < 97 else
        st.sampled_from(bases).map(dumps)))
