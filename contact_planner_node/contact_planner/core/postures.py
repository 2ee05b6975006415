"""Contacts and postures (thesis section 4.2.2).

A candidate contact joins two surfaces; ``contacts`` maps a contact id to the pair
``(surface_a, surface_b)``. A posture is a ``frozenset`` of contact ids in which every surface
appears at most once. Two postures are adjacent when they differ by exactly one contact: adding one
is a *transfer* (Adj+), removing one is a *transit* (Adj-).
"""

from __future__ import annotations

from typing import Iterable, Iterator, Mapping, NamedTuple

Posture = frozenset  # frozenset[str] of contact ids
Contacts = Mapping[str, tuple]  # contact id -> (surface_a, surface_b)

TRANSFER = "transfer"
TRANSIT = "transit"


class Adjacent(NamedTuple):
    """One neighbour of a posture: unpacks as ``(child, transition, contact_id)``."""

    child: Posture
    transition: str  # TRANSFER or TRANSIT
    contact_id: str  # the contact added (transfer) or removed (transit)


def posture(ids: Iterable[str]) -> Posture:
    """A posture from any iterable of contact ids."""
    return frozenset(ids)


def posture_key(p: Iterable[str]) -> tuple:
    """Canonical, hashable, orderable form of a posture: its sorted ids."""
    return tuple(sorted(p))


def format_posture(p: Iterable[str]) -> str:
    return "{" + ", ".join(posture_key(p)) + "}"


def used_surfaces(p: Iterable[str], contacts: Contacts) -> set:
    """The surfaces occupied by the contacts of ``p``."""
    out: set = set()
    for cid in p:
        out.update(contacts[cid])
    return out


def invalid_reason(p: Iterable[str], contacts: Contacts) -> str | None:
    """Why ``p`` is not a posture over ``contacts`` (unknown id, surface used twice), or None."""
    seen: dict = {}
    for cid in posture_key(p):
        if cid not in contacts:
            return f"unknown contact {cid!r}"
        for surface in contacts[cid]:
            if surface in seen:
                return (f"surface {surface!r} is used by both {seen[surface]!r} and {cid!r}")
            seen[surface] = cid
    return None


def is_valid_posture(p: Iterable[str], contacts: Contacts) -> bool:
    return invalid_reason(p, contacts) is None


def adjacent_postures(p: Posture, contacts: Contacts, n_min: int = 0,
                      keep: frozenset = frozenset()) -> Iterator[Adjacent]:
    """Adj(p) = Adj+(p) followed by Adj-(p), each in sorted contact-id order.

    A transfer adds a contact only if both of its surfaces are free in ``p`` (surface uniqueness).
    Children with fewer than ``n_min`` contacts are dropped (the thesis's n_min filter; n_min = 1
    forbids the empty posture). Contacts in ``keep`` are never removed (a robot that keeps its
    feet where they are while its hands work).
    """
    p = frozenset(p)
    taken = used_surfaces(p, contacts)
    for cid in sorted(contacts):
        if cid in p:
            continue
        a, b = contacts[cid]
        if a in taken or b in taken:
            continue
        child = p | {cid}
        if len(child) >= n_min:
            yield Adjacent(child, TRANSFER, cid)
    for cid in sorted(p - frozenset(keep)):
        child = p - {cid}
        if len(child) >= n_min:
            yield Adjacent(child, TRANSIT, cid)
