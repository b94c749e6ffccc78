"""The graph journal's payloads: how each kind of entry is encoded (JSON arrays) and decoded.

The journal is an outbox: every fact destined for the graph is appended, in the same transaction as
its typed history row, as ``(seq, kind, mission_id, payload)``. The graph writer decodes entries back
into model records and turns them into quads (:mod:`mtrr_kg.store.rdfmap`). Payloads are positional
JSON arrays (small, fast); floats are written by ``repr`` so that they round-trip exactly.

Kinds and payloads:

- ``sv``: a state vector, ``[vehicle, msg_id, time, lat, lon, depth, altitude, speed, heading,
  battery, salinity, temperature, vehicle_iri]``
- ``status``: an accepted task status report, ``[vehicle, msg_id, task, status, time, progress,
  vehicle_iri]``
- ``event``: a vehicle event report, ``[vehicle, msg_id, time, type, severity, description,
  vehicle_iri]``

``vehicle_iri`` is the IRI the manager knew the vehicle by when it took the report (None when it knew
none; entries written before it existed lack it): the graph writer uses it as it is, so that the graph
names the vehicle the same way whether an entry is written live or replayed after a crash, whatever is
loaded by then (:func:`vehicle_iri_of`).
- ``dispatch``: a task sent, ``[vehicle_iri, task, type, level, seq, time]``
- ``mission``: a mission's state set, ``[mission_iri, state, time, reason]``
- ``task``: a task's state set, ``[action_iri, state, time]``
- ``plan``: a change of a running mission's plan, ``[number, removed, added]``: the N-Triples it
  took out of and put into the mission graph (a change only takes out values of functional
  properties, so the writer sets each value it took out to the one it put in)
"""

from __future__ import annotations

import json
from datetime import datetime
from typing import Any

from mtrr_kg.model import EventReport, StateVector, TaskStatus, TaskStatusReport

SV, STATUS, EVENT, DISPATCH, MISSION, TASK = "sv", "status", "event", "dispatch", "mission", "task"
PLAN = "plan"
KINDS = (SV, STATUS, EVENT, DISPATCH, MISSION, TASK, PLAN)


def dumps(payload: list[Any]) -> str:
    return json.dumps(payload, separators=(",", ":"), ensure_ascii=False)


def loads(text: str) -> list[Any]:
    value = json.loads(text)
    if not isinstance(value, list):
        raise ValueError("journal payload is not a JSON array")
    return value


def vehicle_iri_of(kind: str, p: list[Any]) -> str | None:
    """The vehicle IRI recorded in a report entry's payload, or None (not recorded, or older entry)."""
    at = {SV: 12, STATUS: 6, EVENT: 6}.get(kind)
    value = p[at] if at is not None and len(p) > at else None
    return value if isinstance(value, str) and value else None


def sv_payload(v: StateVector, vehicle_iri: str | None = None) -> list[Any]:
    return [
        v.vehicle,
        v.msg_id,
        v.time.isoformat(),
        v.lat,
        v.lon,
        v.depth,
        v.altitude,
        v.speed,
        v.heading,
        v.battery,
        v.salinity,
        v.temperature,
        vehicle_iri,
    ]


def sv_record(p: list[Any]) -> StateVector:
    return StateVector(
        vehicle=p[0],
        msg_id=p[1],
        time=datetime.fromisoformat(p[2]),
        lat=p[3],
        lon=p[4],
        depth=p[5],
        altitude=p[6],
        speed=p[7],
        heading=p[8],
        battery=p[9],
        salinity=p[10],
        temperature=p[11],
    )


def status_payload(r: TaskStatusReport, vehicle_iri: str | None = None) -> list[Any]:
    return [r.vehicle, r.msg_id, r.task, r.status.value, r.time.isoformat(), r.progress, vehicle_iri]


def status_record(mission_id: str, p: list[Any]) -> TaskStatusReport:
    return TaskStatusReport(
        vehicle=p[0],
        mission=mission_id,
        task=p[2],
        status=TaskStatus(p[3]),
        time=datetime.fromisoformat(p[4]),
        msg_id=p[1],
        progress=p[5],
    )


def event_payload(e: EventReport, vehicle_iri: str | None = None) -> list[Any]:
    return [e.vehicle, e.msg_id, e.time.isoformat(), e.type, e.severity, e.description, vehicle_iri]


def event_record(p: list[Any]) -> EventReport:
    return EventReport(
        vehicle=p[0],
        msg_id=p[1],
        time=datetime.fromisoformat(p[2]),
        type=p[3],
        severity=p[4],
        description=p[5],
    )
