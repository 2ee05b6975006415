"""A private, checked ROS_DOMAIN_ID for a test session, on a machine other ROS 2 users share.

A domain is chosen at random from the IDs whose DDS ports are safe (below), skipping 0 (every
ROS 2 default) and the caller's own ROS_DOMAIN_ID; it is then

* reserved on this machine with a lock file (``<tmp>/contact_planning_ros_domains/<id>.lock``,
  held by this process until it exits), so that two sessions of this suite starting together
  cannot both take it, and
* checked empty with a short discovery (``domain_activity``): a ROS 2 participant of our own
  joins the domain, and any node, topic or service of anybody else seen within a few seconds
  makes the domain busy; the next candidate is tried.

Which domain IDs are safe. Fast DDS (the RMW of the suite) opens UDP ports by the RTPS formula
with its defaults PB = 7400, DG = 250, PG = 2, d0 = 0, d1 = 10, d2 = 1, d3 = 11:

    discovery multicast  PB + DG * id + d0       user multicast  PB + DG * id + d2
    discovery unicast    PB + DG * id + d1 + PG * p
    user unicast         PB + DG * id + d3 + PG * p      (p: the participant's index, 0, 1, ...)

so domain ``id`` with up to P participants uses ports 7400 + 250 id ... 7400 + 250 id + 11 +
2 (P - 1). Those must stay at most 65535 (so id <= 232) and outside the kernel's ephemeral port
range (/proc/sys/net/ipv4/ip_local_port_range, from which any program's outgoing sockets get
their ports: a collision makes a participant fail to open its port, or lose it to another
program). With Linux's default range 32768-60999 and a budget of 50 participants per domain
(the suite runs about 15 at a time), the safe IDs are 0-101 and 215-232; the range is read
from /proc on every run, so a machine with another range gets the IDs that are safe there.

``python -m tests.support.ros_domain`` prints the safe IDs and the candidate order;
``--first`` prints only the candidate a session would try first (with
CONTACT_PLANNING_TEST_DOMAIN_SEED set, the order is reproducible: scripts/check_isolation.sh
uses that to occupy the domain the suite would pick first); ``--check ID`` reports what a
short discovery sees on domain ID (exit 1 if anything), ``--check ID --expect NAME --listen S``
waits up to S seconds for NAME to be seen (exit 0 when it is).
"""
from __future__ import annotations

import argparse
import fcntl
import os
import random
import sys
import tempfile
import time
from pathlib import Path

# Fast DDS's defaults for the RTPS port formula (see the module docstring).
PORT_BASE, DOMAIN_GAIN, PARTICIPANT_GAIN = 7400, 250, 2
USER_UNICAST_OFFSET = 11  # d3, the largest offset
MAX_DOMAIN_ID = 232       # 7400 + 250 * 233 > 65535
PARTICIPANT_BUDGET = 50
LINUX_DEFAULT_EPHEMERAL = (32768, 60999)
EPHEMERAL_RANGE_FILE = "/proc/sys/net/ipv4/ip_local_port_range"
LOCK_DIR = Path(tempfile.gettempdir()) / "contact_planning_ros_domains"
LISTEN_S = 3.0  # Fast DDS announces a participant at once and every 3 s after that

_held_locks: dict = {}   # domain id -> open lock file (the lock lasts as long as the file)


class DomainUnavailable(RuntimeError):
    pass


# --------------------------------------------------------------------------------------------
# Which IDs are safe
# --------------------------------------------------------------------------------------------
def ephemeral_port_range(path: str = EPHEMERAL_RANGE_FILE) -> tuple:
    try:
        low, high = Path(path).read_text().split()[:2]
        return int(low), int(high)
    except (OSError, ValueError):
        return LINUX_DEFAULT_EPHEMERAL


def domain_ports(domain_id: int, participants: int = PARTICIPANT_BUDGET) -> tuple:
    """(lowest, highest) UDP port that Fast DDS uses on `domain_id` with that many participants."""
    base = PORT_BASE + DOMAIN_GAIN * domain_id
    return base, base + USER_UNICAST_OFFSET + PARTICIPANT_GAIN * (participants - 1)


def safe_domain_ids(ephemeral: tuple | None = None,
                    participants: int = PARTICIPANT_BUDGET) -> list:
    """Domain IDs whose ports stay below 65536 and outside the ephemeral range."""
    low, high = ephemeral or ephemeral_port_range()
    safe = []
    for domain_id in range(0, MAX_DOMAIN_ID + 1):
        first, last = domain_ports(domain_id, participants)
        if last <= 65535 and (last < low or first > high):
            safe.append(domain_id)
    return safe


def candidates(seed=None, exclude=()) -> list:
    """The safe IDs except 0 and `exclude`, in a random order (reproducible with `seed`)."""
    pool = [d for d in safe_domain_ids() if d != 0 and d not in set(exclude)]
    rng = random.Random(seed if seed is not None else f"{os.getpid()}-{time.time_ns()}")
    rng.shuffle(pool)
    return pool


def _seed_from_env():
    return os.environ.get("CONTACT_PLANNING_TEST_DOMAIN_SEED") or None


def _inherited_domain() -> list:
    text = os.environ.get("ROS_DOMAIN_ID", "").strip()
    return [int(text)] if text.isdigit() else []


# --------------------------------------------------------------------------------------------
# Is a domain in use
# --------------------------------------------------------------------------------------------
def domain_activity(domain_id: int, listen_s: float = LISTEN_S, expect: str | None = None) -> list:
    """What a short discovery on `domain_id` sees of other participants: their node names,
    topics and services (empty: nobody there). Discovery as the suite's nodes have it
    (ROS_AUTOMATIC_DISCOVERY_RANGE as set, LOCALHOST by default): whoever it cannot see
    cannot see the suite either. Returns as soon as something is seen, or, with `expect`, as
    soon as an item containing it is seen (e.g. a service name)."""
    import rclpy
    from rclpy.context import Context

    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    context = Context()
    rclpy.init(context=context, domain_id=domain_id)
    own = f"domain_probe_{os.getpid()}_{time.monotonic_ns() % 10**9}"
    try:
        node = rclpy.create_node(own, context=context, enable_rosout=False,
                                 start_parameter_services=False)
        deadline = time.monotonic() + listen_s
        while True:
            seen = _others(node, own)
            found = any(expect in item for item in seen) if expect else bool(seen)
            if found or time.monotonic() >= deadline:
                return seen
            time.sleep(0.1)
    finally:
        rclpy.try_shutdown(context=context)


def _others(node, own: str) -> list:
    seen = [f"node {ns.rstrip('/')}/{name}" for name, ns in node.get_node_names_and_namespaces()
            if name != own]
    for topic, _types in node.get_topic_names_and_types():
        if topic == "/parameter_events":   # the probe's own publisher
            if node.count_publishers(topic) > 1 or node.count_subscribers(topic) > 0:
                seen.append(f"topic {topic} (other endpoints)")
        else:
            seen.append(f"topic {topic}")
    seen += [f"service {name}" for name, _types in node.get_service_names_and_types()
             if not name.startswith(f"/{own}/")]
    return seen


# --------------------------------------------------------------------------------------------
# Claiming one
# --------------------------------------------------------------------------------------------
def _lock(domain_id: int):
    """The lock file of `domain_id`, locked by this process, or None if another holds it."""
    if domain_id in _held_locks:
        return None  # this process took it already (for another purpose)
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    try:
        os.chmod(LOCK_DIR, 0o1777)  # other users' sessions lock here too
    except OSError:
        pass
    path = LOCK_DIR / f"{domain_id}.lock"
    try:
        stream = open(path, "a+")
    except OSError:
        return None  # another user's lock file we may not open: take it as taken
    try:
        os.chmod(path, 0o666)
    except OSError:
        pass
    try:
        fcntl.flock(stream, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        stream.close()
        return None
    stream.seek(0)
    stream.truncate()
    stream.write(f"{os.getpid()} {' '.join(sys.argv)[:200]}\n")
    stream.flush()
    return stream


def claim(domain_id: int, listen_s: float = LISTEN_S) -> int:
    """Lock and check one given domain (e.g. CONTACT_PLANNING_TEST_DOMAIN_ID); raises
    DomainUnavailable, naming what was found, if it is locked or busy."""
    stream = _lock(domain_id)
    if stream is None:
        raise DomainUnavailable(f"ROS domain {domain_id} is locked by another test session "
                                f"({LOCK_DIR / f'{domain_id}.lock'})")
    seen = domain_activity(domain_id, listen_s)
    if seen:
        stream.close()
        raise DomainUnavailable(f"ROS domain {domain_id} is in use: " + ", ".join(seen[:8]))
    _held_locks[domain_id] = stream
    return domain_id


def choose(seed=None, exclude=(), listen_s: float = LISTEN_S, report=None) -> int:
    """The first candidate that is neither locked nor busy, locked for this process."""
    skipped = []
    seed = seed if seed is not None else _seed_from_env()
    for domain_id in candidates(seed, exclude=[*exclude, *_inherited_domain(), *_held_locks]):
        try:
            claim(domain_id, listen_s)
        except DomainUnavailable as why:
            skipped.append(str(why))
            if report:
                report(f"skipped: {why}")
            continue
        return domain_id
    raise DomainUnavailable("no free ROS domain: " + "; ".join(skipped[-5:]))


def release(domain_id: int) -> None:
    stream = _held_locks.pop(domain_id, None)
    if stream is not None:
        stream.close()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--first", action="store_true",
                        help="print the candidate a session tries first (set the seed)")
    parser.add_argument("--check", type=int, metavar="ID", help="what is seen on domain ID")
    parser.add_argument("--expect", metavar="NAME",
                        help="with --check: listen until NAME is seen (exit 0), up to --listen s")
    parser.add_argument("--listen", type=float, default=LISTEN_S, metavar="S")
    parser.add_argument("--choose", action="store_true",
                        help="choose a domain as a session does, print it (the lock ends here)")
    args = parser.parse_args(argv)
    seed = _seed_from_env()
    if args.check is not None:
        seen = domain_activity(args.check, args.listen, args.expect)
        print("\n".join(seen) if seen else f"domain {args.check}: nothing seen")
        if args.expect:
            return 0 if any(args.expect in item for item in seen) else 1
        return 1 if seen else 0
    if args.first:
        print(candidates(seed, exclude=_inherited_domain())[0])
        return 0
    if args.choose:
        print(choose(seed, report=lambda text: print(text, file=sys.stderr)))
        return 0
    low, high = ephemeral_port_range()
    print(f"ephemeral ports {low}-{high}; safe domain IDs: {_ranges(safe_domain_ids())}")
    print("candidate order:", " ".join(map(str, candidates(seed, _inherited_domain()))))
    return 0


def _ranges(ids: list) -> str:
    parts, start = [], None
    for index, value in enumerate(ids):
        if start is None:
            start = value
        if index + 1 == len(ids) or ids[index + 1] != value + 1:
            parts.append(f"{start}-{value}" if value != start else f"{value}")
            start = None
    return ", ".join(parts)


if __name__ == "__main__":
    sys.exit(main())
