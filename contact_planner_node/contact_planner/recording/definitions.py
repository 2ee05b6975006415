"""Full ``ros2msg`` message definitions and type hashes, as rosbag2 writes them into a bag.

rosbag2 (``rosbag2_cpp::LocalMessageDefinitionSource``) stores, for each topic type, the type's
``.msg`` file as installed, followed by every type it depends on (recursively, each one once):
a newline, a line of 80 ``=``, a line ``MSG: <type>`` and that type's ``.msg`` text. The
dependencies of a definition are the field types found in it, taken in sorted order (a
``std::set``), named as they are written in the field (``std_msgs/Header``), a bare name
(``UVCoordinate``) being of the definition's own package. This module does the same from the
``.msg`` files under ``<prefix>/share/<pkg>/msg/`` of the ament prefixes (the ROS wheels install
them into the venv), so a bag written here carries byte for byte the schema rosbag2 would write.

No rclpy import: usable from any plain Python.
"""
from __future__ import annotations

import json
import os
import re
import sys
from functools import lru_cache
from pathlib import Path

__all__ = ["DefinitionNotFound", "full_definition", "type_hash", "msg_file", "normalize_type"]

# rosbag2's MSG_FIELD_TYPE_REGEX: a field type at the start of a line ("foo_msgs/Bar" in
# "foo_msgs/Bar[] bar"), arrays and bounds stripped.
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_PRIMITIVES = frozenset({"bool", "byte", "char", "float32", "float64", "int8", "uint8", "int16",
                         "uint16", "int32", "uint32", "int64", "uint64", "string"})
_ROS_NAME = r"[a-zA-Z][a-zA-Z0-9_]*"
_TYPE_NAME = re.compile(rf"^({_ROS_NAME})/(?:({_ROS_NAME})/)?({_ROS_NAME})$")
DELIMITER = "=" * 80 + "\n"


class DefinitionNotFound(LookupError):
    """No .msg file for a type in any share/ directory of the ament prefixes."""


def normalize_type(type_name: str) -> str:
    """``pkg/Type`` or ``pkg/msg/Type`` -> ``pkg/msg/Type``."""
    match = _TYPE_NAME.match(type_name)
    if not match:
        raise ValueError(f"not a ROS message type name: {type_name!r}")
    package, namespace, name = match.groups()
    return f"{package}/{namespace or 'msg'}/{name}"


def _share_dirs() -> list[Path]:
    dirs = []
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / "share")
    dirs.append(Path(sys.prefix) / "share")
    seen, out = set(), []
    for d in dirs:
        if d not in seen:
            seen.add(d)
            out.append(d)
    return out


@lru_cache(maxsize=None)
def msg_file(type_name: str) -> Path:
    """The installed .msg file of a type (``pkg/Type`` or ``pkg/msg/Type``)."""
    package, namespace, name = normalize_type(type_name).split("/")
    for share in _share_dirs():
        candidate = share / package / namespace / f"{name}.msg"
        if candidate.is_file():
            return candidate
    raise DefinitionNotFound(f"no {package}/{namespace}/{name}.msg under "
                             + ", ".join(str(d) for d in _share_dirs()))


@lru_cache(maxsize=None)
def _msg_text(type_name: str) -> str:
    # rosbag2 reads the file as bytes into a std::string: keep the text exactly (no newline
    # translation).
    return msg_file(type_name).read_bytes().decode("utf-8")


def _dependencies(text: str, package: str) -> list[str]:
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        field_type = match.group(1)
        if field_type in _PRIMITIVES:
            continue
        deps.add(field_type if "/" in field_type else f"{package}/{field_type}")
    # std::set<std::string> iterates in byte order, which is Python's str order for ASCII names.
    return sorted(deps)


@lru_cache(maxsize=None)
def full_definition(type_name: str) -> str:
    """The complete ``ros2msg`` definition of a type, exactly as rosbag2 records it."""
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise RecursionError(f"definition of {type_name} nests too deeply")
        text = _msg_text(name)
        package = normalize_type(name).split("/")[0]
        result = text
        for dep in _dependencies(text, package):
            if dep not in seen:
                seen.add(dep)
                result += "\n" + DELIMITER + f"MSG: {dep}\n" + append(dep, depth - 1)
        return result

    return append(type_name, 50)


@lru_cache(maxsize=None)
def type_hash(type_name: str) -> str:
    """The type's RIHS01 hash from the installed ``.json`` type description ('' if absent).

    rosbag2 (Jazzy) stores it as the channel metadata ``topic_type_hash``; readers such as
    ``rosbags`` check the embedded definitions against it.
    """
    full = normalize_type(type_name)
    try:
        path = msg_file(full).with_suffix(".json")
        description = json.loads(path.read_text(encoding="utf-8"))
    except (DefinitionNotFound, OSError, ValueError):
        return ""
    for entry in description.get("type_hashes", []):
        if entry.get("type_name") == full:
            return str(entry.get("hash_string", ""))
    return ""
