"""Inferred events: what the rules over the graph raise and clear, notified, and a LostContact
turned into a reassignment proposal (mtrr_kg/inference.py)."""

from __future__ import annotations

from typing import Any

from mtrr_kg.inference import EventChange, MissionScope
from mtrr_kg.mission import ending, proposals
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book


def scopes(book: Book) -> list[MissionScope]:
    """What the rules look at: every mission, its vehicles and when each was last heard from."""
    # Silence is measured from arrival on this manager's clock (the registry), never from the
    # vehicles' own stamps: a skewed vehicle clock neither delays nor hastens LostContact. A
    # vehicle not heard since a restart counts from the first evaluation (its remembered last
    # seen is a vehicle stamp: an hour-slow clock would make it look lost at once).
    contacts = book.registry.contacts
    return [
        MissionScope(
            rt.mission,
            dict(rt.vehicles),
            rt.state.is_active,
            heard={
                iri: seen
                for iri, vv in rt.vehicles.items()
                if (c := contacts.get(vv.codename)) is not None and (seen := c.arrived) is not None
            },
        )
        for rt in book.missions.values()
    ]


def notify_events(book: Book, ports: Ports, changes: list[EventChange]) -> None:
    """Notify each event raised or cleared; a LostContact raised proposes the vehicle's work, one
    cleared before its plan was ended withdraws the proposal."""
    for change in changes:
        e = change.event
        detail: dict[str, Any] = {
            "class": e.cls,
            "event": e.iri,
            "severity": e.severity,
            "description": e.description,
            "evidence": list(e.evidence),
        }
        if change.kind == "cleared":
            detail["reason"] = change.reason or "condition ended"
        kind = "event_inferred" if change.kind == "raised" else "event_cleared"
        ports.notify(kind, e.mission_id, e.vehicle, detail)
    for change in changes:
        _lost_contact(book, ports, change)


def _lost_contact(book: Book, ports: Ports, change: EventChange) -> None:
    e = change.event
    rt = book.missions.get(e.mission_id)
    vv = rt.vehicles.get(e.vehicle_iri) if rt is not None else None
    if e.cls != "LostContact" or rt is None or vv is None:
        return
    if change.kind == "raised":
        proposals.lost_contact(book, ports, rt, vv, e.iri, e.description)
        ending.check_mission_end(book, ports, rt)
    elif (p := rt.proposals.get(e.vehicle_iri)) is not None and p.lost:
        # It came back before its plan was ended: nothing to take over.
        del rt.proposals[e.vehicle_iri]
        ports.notify(
            "reassignment_withdrawn",
            rt.mission_id,
            vv.codename,
            {"reason": "contact regained", "actions": [u[0] for u in p.units]},
        )
        ending.check_mission_end(book, ports, rt)
