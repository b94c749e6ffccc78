"""What a picture of a mission shows, gathered from the history: the plan as it runs, the tracks, the
events, the task timeline. Works on a finished mission and on a running one (the history database is
read while the manager writes it).

- **Plan**: the plan text as started, with every recorded plan change applied in order (reassignments
  and edits), so targets show the plan as it runs; each vehicle's targets are numbered in plan order
  at the level the vehicle is sent (low-level steps for vehicles without an onboard planner).
- **Tracks**: each vehicle's state vectors in the mission, by time.
- **Events**: each vehicle event report, placed at the vehicle's position nearest in time.
- **Timeline**: per vehicle, each task's spans (dispatched → running → completed/failed/aborted),
  reassignments (plan changes) and pauses of the mission.
"""

from __future__ import annotations

import bisect
from dataclasses import dataclass, field
from datetime import datetime

from rdflib import Graph, URIRef
from rdflib.term import Node
from shapely import wkt
from shapely.errors import ShapelyError
from shapely.geometry import Point, Polygon

from mtrr_kg import vocab
from mtrr_kg.errors import InputError, UnknownMission
from mtrr_kg.store.history import History
from mtrr_kg.store.history.records import DispatchRecord

__all__ = ["Event", "MissionPicture", "Span", "Target", "gather"]


@dataclass(frozen=True)
class Target:
    """One task target of a vehicle: ``number`` in plan order, at (``lat``, ``lon``)."""

    vehicle: str
    number: int
    lat: float
    lon: float
    task_type: str
    action: str


@dataclass(frozen=True)
class Event:
    """A vehicle event, where the vehicle was when it reported it (None when it never reported a position)."""

    vehicle: str
    time: datetime
    type: str
    severity: str
    description: str
    lat: float | None
    lon: float | None


@dataclass(frozen=True)
class Span:
    """A task of a vehicle in one state from ``start`` to ``end`` (None: still in it)."""

    vehicle: str
    action: str
    label: str
    state: str
    start: datetime
    end: datetime | None


@dataclass
class MissionPicture:
    """Everything the map and the timeline draw for one mission."""

    mission_id: str
    state: str
    vehicles: list[str]
    area: list[tuple[float, float]] = field(default_factory=list)  # (lat, lon) ring
    tracks: dict[str, list[tuple[datetime, float, float]]] = field(default_factory=dict)
    targets: list[Target] = field(default_factory=list)
    events: list[Event] = field(default_factory=list)
    spans: list[Span] = field(default_factory=list)
    changes: list[tuple[datetime, str]] = field(default_factory=list)  # (time, what changed)
    pauses: list[tuple[datetime, datetime | None]] = field(default_factory=list)
    started: datetime | None = None
    ended: datetime | None = None


def _plan(history: History, mission_id: str, text: str) -> Graph:
    graph = Graph()
    try:
        graph.parse(data=text, format="turtle")
        for change in history.plan_changes(mission_id):
            if change.removed.strip():
                graph -= Graph().parse(data=change.removed, format="nt")
            if change.added.strip():
                graph += Graph().parse(data=change.added, format="nt")
    except Exception as exc:  # rdflib raises many types for bad text; the record is damaged
        raise InputError(f"mission {mission_id!r}: the plan in the history does not parse ({exc})") from exc
    return graph


def _wkt(graph: Graph, node: Node | None) -> object | None:
    if node is None:
        return None
    for literal in graph.objects(node, vocab.GEO.asWKT):
        try:
            geometry: object = wkt.loads(str(literal))
            return geometry
        except (ShapelyError, ValueError):
            return None
    return None


def _int(node: Node | None) -> int:
    try:
        return int(str(node))
    except (TypeError, ValueError):
        return 0


def _local(iri: str) -> str:
    return iri.rstrip("/").rsplit("/", 1)[-1].rsplit("#", 1)[-1]


def gather(history: History, mission_id: str) -> MissionPicture:
    """The picture of ``mission_id`` from ``history``; UnknownMission when there is no such mission."""
    record = history.mission(mission_id)
    if record is None:
        raise UnknownMission(f"no mission {mission_id!r} in the history")
    codenames = dict(record.vehicles)
    picture = MissionPicture(mission_id, record.state.value, sorted(codenames.values()))
    plan = _plan(history, mission_id, record.plan_text)
    mission = URIRef(record.iri)
    area = _wkt(plan, plan.value(mission, vocab.operatingArea))
    if isinstance(area, Polygon):
        picture.area = [(lat, lon) for lon, lat in area.exterior.coords]

    dispatches = history.dispatches(mission_id)
    level = {codenames.get(d.vehicle_iri, d.vehicle_iri): d.task.level for d in reversed(dispatches)}
    kind = {"high": vocab.HighLevelAction, "low": vocab.LowLevelAction}
    for vehicle_iri, codename in codenames.items():
        wanted = kind[level.get(codename, "high")]
        actions = [
            a
            for a in plan.subjects(vocab.assignedTo, URIRef(vehicle_iri))
            if (a, vocab.RDF.type, wanted) in plan
        ]
        if not actions:  # a vehicle whose plan has one level only
            actions = list(plan.subjects(vocab.assignedTo, URIRef(vehicle_iri)))

        def order(action: Node) -> tuple[int, int]:
            parent = plan.value(action, vocab.parentAction)
            return (
                _int(plan.value(parent, vocab.sequence)) if parent is not None else 0,
                _int(plan.value(action, vocab.sequence)),
            )

        for number, action in enumerate(sorted(actions, key=order), start=1):
            point = _wkt(plan, plan.value(action, vocab.target))
            if isinstance(point, Point):
                task_type = _local(str(plan.value(action, vocab.taskType) or ""))
                picture.targets.append(Target(codename, number, point.y, point.x, task_type, str(action)))

    for codename in picture.vehicles:
        vectors = history.state_vectors(vehicle=codename, mission_id=mission_id)
        picture.tracks[codename] = [(v.time, v.lat, v.lon) for v in vectors]
    for record_ in history.events(mission_id):
        report = record_.report
        track = picture.tracks.get(report.vehicle, [])
        lat = lon = None
        if track:
            times = [t for t, _, _ in track]
            i = min(bisect.bisect_left(times, report.time), len(track) - 1)
            if i > 0 and abs((times[i - 1] - report.time).total_seconds()) < abs(
                (times[i] - report.time).total_seconds()
            ):
                i -= 1
            _, lat, lon = track[i]
        picture.events.append(
            Event(report.vehicle, report.time, report.type, report.severity, report.description, lat, lon)
        )
    _timeline(history, mission_id, picture, codenames, dispatches)
    return picture


def _timeline(
    history: History,
    mission_id: str,
    picture: MissionPicture,
    codenames: dict[str, str],
    dispatches: list[DispatchRecord],
) -> None:
    """The picture's timeline from the history: task spans, plan changes, pauses, start and end."""
    _task_spans(history, mission_id, picture, codenames, dispatches)
    _plan_changes(history, mission_id, picture, codenames)
    _pauses(history, mission_id, picture)


def _task_spans(
    history: History,
    mission_id: str,
    picture: MissionPicture,
    codenames: dict[str, str],
    dispatches: list[DispatchRecord],
) -> None:
    """The tasks' spans per vehicle: one per state held, DISPATCHED and RUNNING until the next."""
    owner = {d.task.task: codenames.get(d.vehicle_iri, d.vehicle_iri) for d in dispatches}
    label = {d.task.task: f"{d.task.seq} {d.task.type}" for d in dispatches}
    opened: dict[str, tuple[str, datetime]] = {}
    for change in history.task_state_log(mission_id):
        action = change.action_iri
        if action is None or action not in owner:
            continue
        if action in opened and opened[action][0] == change.state:
            continue  # a progress report repeats RUNNING: the span goes on
        previous = opened.pop(action, None)
        if previous is not None:
            picture.spans.append(
                Span(owner[action], action, label[action], previous[0], previous[1], change.time)
            )
        if change.state in ("DISPATCHED", "RUNNING"):
            opened[action] = (change.state, change.time)
        else:
            picture.spans.append(
                Span(owner[action], action, label[action], change.state, change.time, change.time)
            )
    for action, (state, start) in opened.items():
        picture.spans.append(Span(owner[action], action, label[action], state, start, None))
    picture.spans.sort(key=lambda s: (s.vehicle, s.start))


def _plan_changes(
    history: History, mission_id: str, picture: MissionPicture, codenames: dict[str, str]
) -> None:
    """Each plan change, when and what (a reassignment's vehicles, an edit's kind and vehicle)."""
    for plan_change in history.plan_changes(mission_id):
        what = plan_change.kind
        detail = plan_change.detail
        if plan_change.kind == "reassign":
            source = codenames.get(str(detail.get("from")), _local(str(detail.get("from", ""))))
            target = codenames.get(str(detail.get("to")), _local(str(detail.get("to", ""))))
            what = f"reassign {source} → {target}"
        elif plan_change.kind == "edit":
            what = f"edit: {detail.get('edit', '')} {detail.get('vehicle', '')}".strip()
        picture.changes.append((plan_change.time, what))


def _pauses(history: History, mission_id: str, picture: MissionPicture) -> None:
    """The mission's pauses (an open one ends with None), its start and, once final, its end."""
    paused_at: datetime | None = None
    log = history.mission_state_log(mission_id)
    for entry in log:
        if entry.state == "PAUSED" and paused_at is None:
            paused_at = entry.time
        elif entry.state != "PAUSED" and paused_at is not None:
            picture.pauses.append((paused_at, entry.time))
            paused_at = None
    if paused_at is not None:
        picture.pauses.append((paused_at, None))
    if log:
        picture.started = log[0].time
        if log[-1].state in ("COMPLETED", "ABORTED", "FAILED"):
            picture.ended = log[-1].time
