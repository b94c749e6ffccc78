"""Feeding the console's state from the manager: observer hooks only, never a poll of the stores.

:class:`ConsoleFeed` registers three callbacks on a :class:`~mtrr_kg.manager.MissionManager`:
notifications (:meth:`~mtrr_kg.manager.MissionManager.observe`), committed state vectors
(``observe_vectors``) and changed task states (``observe_tasks``). Each runs on the manager's thread
under its lock, so it reads the mission in memory (:func:`mission_view`) as the manager left it and
hands a plain view to :class:`~mtrr_kg.web.console.state.ConsoleState`. At creation it takes the
manager's missions and fleet as they are, so missions restored after a restart show their true state.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from datetime import datetime
from functools import lru_cache
from typing import Any

import shapely
import shapely.geometry
from rdflib import URIRef
from rdflib.namespace import PROV

from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.manager import MissionManager, MissionRuntime
from mtrr_kg.model import Notification, StateVector, TaskState
from mtrr_kg.web.console.state import ConsoleState

log = logging.getLogger(__name__)

#: Notifications after which the registry rows (availability, current mission) are read again.
_FLEET_KINDS = ("fleet_", "vehicle_", "mission_")


def _iso(t: datetime) -> str:
    return t.isoformat().replace("+00:00", "Z")


def local_name(iri: str) -> str:
    """The part of an IRI after its last ``#`` or ``/`` (how the console labels actions)."""
    return iri.rsplit("#", 1)[-1].rsplit("/", 1)[-1] or iri


@lru_cache(maxsize=4096)
def geometry(wkt: str | None) -> dict[str, Any] | None:
    """GeoJSON of a WKT literal (GeoSPARQL: an optional leading CRS IRI, lon lat order), None when
    absent or unreadable (the plan was validated; a console never fails on a geometry)."""
    if not wkt:
        return None
    body = wkt.strip()
    if body.startswith("<"):
        body = body[body.find(">") + 1 :]
    try:
        shape = shapely.from_wkt(body)
    except Exception:  # shapely raises its own GEOSException family
        return None
    mapped: dict[str, Any] = shapely.geometry.mapping(shape)
    return mapped


def _task_rows(rt: MissionRuntime, vv: VirtualVehicle) -> list[dict[str, Any]]:
    """A vehicle's tasks in dispatch order, each with what the operator needs to read its state."""
    rows: list[dict[str, Any]] = []
    current = vv.current()
    listed = set()
    for index, task in enumerate(vv.tasks):
        listed.add(task.task)
        state = vv.states.get(task.task, TaskState.PENDING)
        if state is TaskState.COMPLETED:
            place = "done"
        elif current is not None and task.task == current.task:
            place = "waiting" if task.task in rt.waiting else "current"
        elif state.is_final:
            place = state.value.lower()
        else:
            place = "waiting" if task.task in rt.waiting else "queued"
        origin = rt.plan.value(URIRef(task.task), PROV.wasDerivedFrom)
        rows.append(
            {
                "task": task.task,
                "label": local_name(task.task),
                "type": task.type,
                "seq": index + 1,
                "state": state.value,
                "place": place,
                "copy_of": None if origin is None else local_name(str(origin)),
                "depends_on": [local_name(d) for d in rt.waiting.get(task.task, ("", ()))[1]],
                "target": geometry(task.params.get("target")),
            }
        )
    # Tasks taken out of the plan by a change keep their state in the controller, not in its list.
    for task_id, state in vv.states.items():
        if task_id not in listed:
            rows.append(
                {
                    "task": task_id,
                    "label": local_name(task_id),
                    "type": None,
                    "seq": None,
                    "state": state.value,
                    "place": "withdrawn",
                    "copy_of": None,
                    "depends_on": [],
                    "target": None,
                }
            )
    return rows


def mission_view(rt: MissionRuntime) -> dict[str, Any]:
    """What the console shows of a mission: its state, area, and per vehicle its tasks and progress.

    Must be called under the manager's lock (from an observer, or through ``manager.inspect``)."""
    vehicles = []
    for vv in sorted(rt.vehicles.values(), key=lambda v: v.codename):
        tasks = _task_rows(rt, vv)
        cur = vv.current()
        vehicles.append(
            {
                "vehicle": vv.codename,
                "level": vv.level,
                "plan": vv.plan_state,
                "current": None if cur is None else local_name(cur.task),
                "done": sum(1 for t in tasks if t["place"] == "done"),
                "total": sum(1 for t in tasks if t["place"] != "withdrawn"),
                "tasks": tasks,
            }
        )
    proposals = [
        {
            "vehicle": rt.vehicles[source].codename if source in rt.vehicles else local_name(source),
            "reason": p.reason,
            "actions": [local_name(u[0]) for u in p.units],
        }
        for source, p in rt.proposals.items()
    ]
    return {
        "mission": rt.mission_id,
        "state": rt.state.value,
        "mode": rt.mode,
        "area": geometry(rt.mission.area_wkt),
        "reference": geometry(rt.mission.reference_wkt),
        "changes": rt.changes,
        "vehicles": vehicles,
        "proposals": proposals,
    }


#: Notifications that end a mission (its duration stops there).
_ENDS = ("mission_completed", "mission_aborted", "mission_failed")


class ConsoleFeed:
    """Keeps a :class:`ConsoleState` current with one manager (see the module docstring).

    It also keeps the missions' timings summary: when each started and ended (from the notifications;
    for a mission restored after a restart, its start as the history recorded it, read once), and
    when each task entered its current state as the console saw it change."""

    def __init__(self, manager: MissionManager, state: ConsoleState) -> None:
        self.manager = manager
        self.state = state
        self._started: dict[str, str] = {}
        self._ended: dict[str, str] = {}
        self._since: dict[tuple[str, str], tuple[str, str]] = {}  # (mission, task) → (state, time)

    def _view(self, rt: MissionRuntime) -> dict[str, Any]:
        view = mission_view(rt)
        now = _iso(self.manager.clock())
        for vehicle in view["vehicles"]:
            for task in vehicle["tasks"]:
                key = (rt.mission_id, task["task"])
                seen = self._since.get(key)
                if seen is None or seen[0] != task["state"]:
                    # First sight (at start or after a restart: no earlier time is known) or a change.
                    seen = (task["state"], now)
                    self._since[key] = seen
                task["since"] = seen[1]
        view["timings"] = {
            "started": self._started.get(rt.mission_id),
            "ended": self._ended.get(rt.mission_id),
        }
        return view

    def attach(self) -> None:
        """Register the observers, then take the manager's current missions and fleet (under its
        lock, so no change falls between the two)."""

        def initial(m: MissionManager) -> None:
            m.observe(self.on_notification)
            m.observe_vectors(self.on_vectors)
            m.observe_tasks(self.on_tasks)
            self.state.set_fleet(m.fleet_list())
            for rt in m.missions.values():
                record = m.history.mission(rt.mission_id)  # once, at start: when it was started
                if record is not None:
                    self._started[rt.mission_id] = _iso(record.created)
                self.state.set_mission(self._view(rt))

        self.manager.inspect(initial)

    # The callbacks run inside the manager's activities: a failure here must never fail a report.
    def on_notification(self, n: Notification) -> None:
        try:
            self.state.add_notification(n)
            if n.mission is not None and n.kind == "mission_started":
                self._started[n.mission] = _iso(n.time)
            elif n.mission is not None and n.kind in _ENDS:
                self._ended[n.mission] = _iso(n.time)
            if n.mission is not None and (rt := self.manager.missions.get(n.mission)) is not None:
                self.state.set_mission(self._view(rt))
            if n.kind.startswith(_FLEET_KINDS):
                self.state.set_fleet(self.manager.fleet_list())
        except Exception:
            log.exception("console: notification %s not shown", n.kind)

    def on_vectors(self, vectors: Sequence[StateVector]) -> None:
        try:
            self.state.add_vectors(vectors)
        except Exception:
            log.exception("console: state vectors not shown")

    def on_tasks(self, mission_id: str) -> None:
        try:
            rt = self.manager.missions.get(mission_id)
            if rt is not None:
                self.state.set_mission(self._view(rt))
        except Exception:
            log.exception("console: tasks of mission %s not shown", mission_id)
