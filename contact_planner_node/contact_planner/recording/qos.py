"""QoS profiles in rosbag2's ``offered_qos_profiles`` YAML (metadata version 9, ROS 2 Jazzy).

rosbag2 stores, per topic, the list of QoS profiles its publishers offered::

    - history: keep_last
      depth: 1000
      reliability: reliable
      durability: volatile
      deadline:
        sec: 9223372036
        nsec: 854775807
      lifespan:
        sec: 9223372036
        nsec: 854775807
      liveliness: automatic
      liveliness_lease_duration:
        sec: 9223372036
        nsec: 854775807
      avoid_ros_namespace_conventions: false

Policies are the rmw names (version 9; older bags used the enum integers, which
:func:`parse_qos_yaml` also reads). Durations that the publisher left unspecified are written as
what a Jazzy rmw reports for them, RMW_DURATION_INFINITE (9223372036 s 854775807 ns), as
``ros2 bag record`` would have recorded them. ``ros2 bag play`` restores reliability,
durability, deadline, lifespan and liveliness from it (history is its own default); our
``replay`` also restores history and depth.

No rclpy import: a profile is given as a dict or as anything with rclpy ``QoSProfile``'s
attributes (duck typed).
"""
from __future__ import annotations

from dataclasses import dataclass

import yaml

__all__ = ["QosSpec", "qos_profile_yaml", "parse_qos_yaml", "INFINITE_SEC", "INFINITE_NSEC"]

INFINITE_SEC = 9223372036
INFINITE_NSEC = 854775807

_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                4: "best_available"}
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
               4: "best_available"}
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
               5: "best_available"}
# What Fast DDS (the Jazzy wheels' one rmw) offers for "system default".
_SYSTEM_DEFAULT = {"history": "keep_last", "reliability": "reliable", "durability": "volatile",
                   "liveliness": "automatic"}


@dataclass(frozen=True)
class QosSpec:
    """The parts of a QoS profile that matter for replay (parsed from a bag)."""
    history: str = "keep_last"
    depth: int = 10
    reliability: str = "reliable"
    durability: str = "volatile"


def _policy(value, table: dict, key: str) -> str:
    if value is None:
        return _SYSTEM_DEFAULT[key]
    if isinstance(value, str):
        name = value.lower()
    else:
        raw = getattr(value, "value", value)  # an rclpy enum member or a plain int
        name = table.get(int(raw), "unknown")
    if name == "system_default":
        return _SYSTEM_DEFAULT[key]
    return name


def _duration(value) -> dict:
    """A duration (rclpy Duration, nanoseconds int, {sec, nsec} or None) as {sec, nsec}."""
    if value is None:
        return {"sec": INFINITE_SEC, "nsec": INFINITE_NSEC}
    if isinstance(value, dict):
        sec, nsec = int(value.get("sec", 0)), int(value.get("nsec", 0))
    else:
        total = int(getattr(value, "nanoseconds", value))
        sec, nsec = divmod(total, 1_000_000_000)
    if sec == 0 and nsec == 0:  # unspecified
        return {"sec": INFINITE_SEC, "nsec": INFINITE_NSEC}
    return {"sec": sec, "nsec": nsec}


def _get(profile, name, default=None):
    if isinstance(profile, dict):
        return profile.get(name, default)
    return getattr(profile, name, default)


def qos_profile_yaml(*profiles) -> str:
    """rosbag2's ``offered_qos_profiles`` YAML of one or more profiles.

    Each profile is an rclpy ``QoSProfile`` (or anything with its attributes) or a dict with any
    of the keys history, depth, reliability, durability, deadline, lifespan, liveliness,
    liveliness_lease_duration, avoid_ros_namespace_conventions (policies as rmw names or enum
    values, durations as nanoseconds or {sec, nsec}). A string is returned unchanged (already
    YAML).
    """
    if len(profiles) == 1 and isinstance(profiles[0], str):
        return profiles[0]
    items = []
    for profile in profiles:
        items.append({
            "history": _policy(_get(profile, "history"), _HISTORY, "history"),
            "depth": int(_get(profile, "depth", 10) or 0),
            "reliability": _policy(_get(profile, "reliability"), _RELIABILITY, "reliability"),
            "durability": _policy(_get(profile, "durability"), _DURABILITY, "durability"),
            "deadline": _duration(_get(profile, "deadline")),
            "lifespan": _duration(_get(profile, "lifespan")),
            "liveliness": _policy(_get(profile, "liveliness"), _LIVELINESS, "liveliness"),
            "liveliness_lease_duration": _duration(_get(profile, "liveliness_lease_duration")),
            "avoid_ros_namespace_conventions":
                bool(_get(profile, "avoid_ros_namespace_conventions", False)),
        })
    dumper = getattr(yaml, "CSafeDumper", yaml.SafeDumper)
    return yaml.dump(items, Dumper=dumper, default_flow_style=False, sort_keys=False).strip()


def parse_qos_yaml(text: str) -> list[QosSpec]:
    """The profiles of an ``offered_qos_profiles`` string (version 9 names or older integers)."""
    if not text or not text.strip():
        return []
    loaded = yaml.safe_load(text)
    if not isinstance(loaded, list):
        raise ValueError("offered_qos_profiles is not a YAML list")
    specs = []
    for item in loaded:
        specs.append(QosSpec(
            history=_policy(item.get("history"), _HISTORY, "history"),
            depth=int(item.get("depth", 10) or 0),
            reliability=_policy(item.get("reliability"), _RELIABILITY, "reliability"),
            durability=_policy(item.get("durability"), _DURABILITY, "durability"),
        ))
    return specs
