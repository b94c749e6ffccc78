"""Listing a mission's events (``mtrr events``): the vehicles' own event reports and the inferred
events, from the history (their notifications) or from the graph (their nodes), oldest first.

Moved out of :mod:`mtrr_kg.inference` (which re-exports these names); the rules live there.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Literal as TypingLiteral

from rdflib import Literal
from rdflib.term import Node

from mtrr_kg import vocab
from mtrr_kg.errors import UnknownMission
from mtrr_kg.queries import load_query, run_select
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.history import History

__all__ = ["EventRow", "events_from_graph", "events_from_history"]


def _datetime(term: Node) -> datetime:
    if isinstance(term, Literal):
        value = term.toPython()
        if isinstance(value, datetime):
            return value if value.tzinfo is not None else value.replace(tzinfo=UTC)
    raise ValueError(f"not a dateTime: {term!r}")


@dataclass(frozen=True)
class EventRow:
    """One line of ``mtrr events``: a vehicle's own event report or an inferred event."""

    time: datetime | None
    source: TypingLiteral["vehicle", "inferred"]
    kind: str  # the vehicle's event type, or the inferred event's class (local name)
    severity: str
    vehicle: str
    description: str
    cleared: datetime | None = None
    event: str = ""  # the inferred event's IRI, or the vehicle report's msg_id

    def as_dict(self) -> dict[str, object]:
        return {
            "time": self.time.isoformat() if self.time else None,
            "source": self.source,
            "kind": self.kind,
            "severity": self.severity,
            "vehicle": self.vehicle,
            "description": self.description,
            "cleared": self.cleared.isoformat() if self.cleared else None,
            "event": self.event,
        }


def _order(rows: list[EventRow]) -> list[EventRow]:
    far = datetime.min.replace(tzinfo=UTC)
    return sorted(rows, key=lambda r: (r.time or far, r.event))


def events_from_history(history: History, mission_id: str) -> list[EventRow]:
    """A mission's events from the history, oldest first: the vehicles' event reports and the
    inferred events (their ``event_inferred`` notifications, with the time of the matching
    ``event_cleared``). Raises :class:`~mtrr_kg.errors.UnknownMission` when history has no such mission.
    """
    if history.mission(mission_id) is None:
        raise UnknownMission(f"no mission {mission_id!r} in the history")
    rows = [
        EventRow(
            rec.report.time,
            "vehicle",
            rec.report.type,
            rec.report.severity,
            rec.report.vehicle,
            rec.report.description,
            event=rec.report.msg_id,
        )
        for rec in history.events(mission_id)
    ]
    notes = history.notifications(mission_id)
    cleared = {str(n.detail.get("event")): n.time for n in notes if n.kind == "event_cleared"}
    for n in notes:
        if n.kind != "event_inferred":
            continue
        iri = str(n.detail.get("event", ""))
        rows.append(
            EventRow(
                n.time,
                "inferred",
                str(n.detail.get("class", "")),
                str(n.detail.get("severity", "")),
                n.vehicle or "",
                str(n.detail.get("description", "")),
                cleared.get(iri),
                iri,
            )
        )
    return _order(rows)


def events_from_graph(graph: GraphStore, mission_id: str) -> list[EventRow]:
    """A mission's events as the graph holds them, oldest first: vehicle event reports (from
    ``queries/analyst/mission-events.rq``) and inferred events (``queries/rules/inferred-events.rq``).
    Raises :class:`~mtrr_kg.errors.UnknownMission` when the graph holds no such mission."""
    mgraph = vocab.mission_graph(mission_id)
    if not graph.ask(load_query("store/mission-stored").text, {"missionGraph": mgraph}):
        raise UnknownMission(f"no mission {mission_id!r} in the graph store")
    codes = {
        str(r["vehicle"]): str(r["codename"])
        for r in run_select(graph, "rules/codenames", fleetGraph=vocab.FLEET_GRAPH)
    }
    rows: list[EventRow] = []
    for r in run_select(graph, "analyst/mission-events", missionId=mission_id):
        if str(r["source"]) != "vehicle":
            continue
        rows.append(
            EventRow(
                _datetime(r["time"]),
                "vehicle",
                str(r.get("kind", "")),
                str(r.get("severity", "")),
                codes.get(str(r["vehicle"]), str(r["vehicle"])),
                str(r.get("description", "")),
                None,
                str(r["event"]),
            )
        )
    for r in run_select(graph, "rules/inferred-events", missionGraph=mgraph, fleetGraph=vocab.FLEET_GRAPH):
        rows.append(
            EventRow(
                _datetime(r["time"]),
                "inferred",
                str(r["class"]).rsplit("#", 1)[-1],
                str(r.get("severity", "")),
                str(r.get("codename", r["vehicle"])),
                str(r.get("description", "")),
                _datetime(r["cleared"]) if "cleared" in r else None,
                str(r["event"]),
            )
        )
    return _order(rows)
