"""What the mission rooms share: the missions the manager runs, and its book of vehicles and waits.

Everything here is plain state, with no side effect: no store, no transport, no clock. The rooms
(:mod:`mtrr_kg.mission`) read and change it; the front class (:mod:`mtrr_kg.mission.front`) holds
the lock that makes their changes atomic.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from typing import TYPE_CHECKING, Any, Literal

from rdflib import Graph, URIRef
from rdflib.term import Node

from mtrr_kg import vocab
from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.model import Mission, MissionState, StateVector, TaskState, Vehicle
from mtrr_kg.outcome import MissionOutcome
from mtrr_kg.registry import AvailabilityTracker
from mtrr_kg.transport.base import AckToken

if TYPE_CHECKING:
    from mtrr_kg.mission.handover import HeldReport

Mode = Literal["task", "full"]
#: What the manager does with the remaining work of a vehicle that failed, lost contact or was
#: aborted: propose a capable vehicle to the operator, reassign it at once, or nothing.
Adaptation = Literal["notify", "auto", "off"]
ADAPTATION_POLICIES: tuple[str, ...] = ("notify", "auto", "off")

Triple = tuple[Node, Node, Node]


@dataclass
class Wait:
    """Something waiting for vehicles to answer a REPORT_STATE request: a pending start or a
    ``fleet status --refresh``. ``resolve`` runs once, under the lock, when every vehicle is available
    or the deadline has passed."""

    vehicles: frozenset[str]  # codenames
    deadline: datetime
    resolve: Callable[[], None]
    mission_id: str | None = None  # a pending start's mission
    vehicle_iris: frozenset[str] = frozenset()
    #: codename → IRI of a pending start's vehicles, as its plan's fleet names them.
    codenames: Mapping[str, str] = field(default_factory=dict)


@dataclass
class Proposal:
    """Remaining work of one vehicle, proposed for reassignment (docs/adaptation.md).

    ``units`` are ``(high-level action, undone low-level steps)`` pairs; ``lost`` is True when the
    vehicle lost contact and its plan is still running (ending it is part of the reassignment).
    """

    source: str  # vehicle IRI
    units: list[tuple[str, tuple[str, ...]]]
    reason: str
    trigger: str | None = None
    lost: bool = False
    notified: tuple[str, ...] | None = None  # the candidates last notified (notify once per change)


@dataclass
class MissionRuntime:
    """A mission the manager is running: its plan, its virtual vehicles and its state."""

    mission: Mission
    mode: Mode
    state: MissionState
    vehicles: dict[str, VirtualVehicle]  # vehicle IRI → virtual vehicle
    #: The plan as it runs (skolemized, as stored in the mission graph): the plan as started plus
    #: every plan change applied since (mtrr_kg/adaptation.py).
    plan: Graph = field(default_factory=Graph)
    changes: int = 0  # plan changes applied so far
    #: Work of vehicles that failed, lost contact or were aborted, waiting for another vehicle
    #: (source vehicle IRI → proposal).
    proposals: dict[str, Proposal] = field(default_factory=dict)
    #: Tasks held back by mtrr:dependsOn: task IRI → (vehicle IRI, what it waits for), notified once.
    waiting: dict[str, tuple[str, tuple[str, ...]]] = field(default_factory=dict)
    #: What the mission did, once it is over (mtrr_kg/outcome.py).
    outcome: MissionOutcome | None = None

    @property
    def mission_id(self) -> str:
        return self.mission.mission_id

    def by_codename(self, codename: str) -> VirtualVehicle | None:
        for vv in self.vehicles.values():
            if vv.codename == codename:
                return vv
        return None

    def summary(self) -> dict[str, Any]:
        outcomes = self.outcome.detail()["vehicles"] if self.outcome is not None else {}
        return {
            "mission": self.mission_id,
            "state": self.state.value,
            "mode": self.mode,
            "vehicles": {
                vv.codename: {
                    "level": vv.level,
                    "plan": vv.plan_state,
                    "current": (cur.task if (cur := vv.current()) else None),
                    # What a reassigned copy is ("copy of a3": mtrr_kg/adaptation.py), else None.
                    "current_label": _label(self.plan, cur.task) if cur else None,
                    "done": sum(1 for s in vv.states.values() if s is TaskState.COMPLETED),
                    "tasks": len(vv.tasks),
                    **({"outcome": outcomes[vv.codename]["outcome"]} if vv.codename in outcomes else {}),
                }
                for vv in self.vehicles.values()
            },
            **({"outcome": self.outcome.summary()} if self.outcome is not None else {}),
        }


def _label(plan: Graph, iri: str) -> str | None:
    label = plan.value(URIRef(iri), vocab.RDFS.label)
    return None if label is None else str(label)


@dataclass
class Book:
    """The manager's state, shared by every room: missions, the fleet registry, who is where, what
    waits. Changed only under the front class's lock."""

    #: mission id → the missions run since this manager started (active or over).
    missions: dict[str, MissionRuntime] = field(default_factory=dict)
    #: Known vehicles, IRI → record.
    fleet: dict[str, Vehicle] = field(default_factory=dict)
    #: Their descriptions, for the validation of later plans.
    fleet_graph: Graph = field(default_factory=Graph)
    #: codename → vehicle IRI of every known vehicle (the writer names vectors' vehicles with it).
    codename_iris: dict[str, str] = field(default_factory=dict)
    #: codename → active mission id (the routing of reports).
    vehicle_mission: dict[str, str] = field(default_factory=dict)
    #: Pending starts and refreshes waiting for vehicles to answer REPORT_STATE.
    waits: list[Wait] = field(default_factory=list)
    #: State vectors held for a group commit, with the mission each was routed to.
    #: Held state vectors: (vector, its mission, the acknowledgement owed once committed).
    intake: list[tuple[StateVector, str | None, AckToken | None]] = field(default_factory=list)
    #: Accepted COMPLETED reports whose commit rides with the next task's dispatch, by (vehicle,
    #: msg_id) (mtrr_kg/mission/handover.py).
    held: dict[tuple[str, str], HeldReport] = field(default_factory=dict)
    #: (mission id, codename) → the vehicle's current task when its mission was restored: only there
    #: may a report of the next task stand for a lost hand-over (mtrr_kg/mission/reports.py).
    restored: dict[tuple[str, str], str] = field(default_factory=dict)
    #: Every vehicle's availability (docs/fleet.md).
    registry: AvailabilityTracker = field(default_factory=AvailabilityTracker)
    #: Missions that ended and whose end hook (final flush, rules) has not run yet: the front
    #: class runs it once its lock is released (:meth:`mtrr_kg.mission.front.MissionManager.end_hook`).
    ended: list[str] = field(default_factory=list)

    def release(self, vv: VirtualVehicle) -> None:
        """Stop routing ``vv``'s reports to its mission (its plan there is over)."""
        if self.vehicle_mission.get(vv.codename) == vv.mission_id:
            del self.vehicle_mission[vv.codename]

    def route(self, rt: MissionRuntime) -> None:
        """Route the reports of ``rt``'s vehicles whose plan is not over to ``rt``."""
        for vv in rt.vehicles.values():
            if not vv.finished:
                self.vehicle_mission[vv.codename] = rt.mission_id

    def forget(self, mission_id: str) -> list[str]:
        """Drop a mission from the book; returns the codenames it held (now released)."""
        self.missions.pop(mission_id, None)
        held = [c for c, mid in self.vehicle_mission.items() if mid == mission_id]
        for codename in held:
            del self.vehicle_mission[codename]
        return held

    def remember_fleet(self, desc: Graph, vehicles: Mapping[str, Vehicle]) -> None:
        """Take ``vehicles`` into the registry, with ``desc`` as their descriptions."""
        for iri in vehicles:
            self.fleet_graph.remove((URIRef(iri), None, None))
        for triple in desc:
            self.fleet_graph.add(triple)
        self.fleet.update(vehicles)
        self.codename_iris.update({v.codename: iri for iri, v in vehicles.items()})

    def knows(self, codename: str) -> bool:
        """A vehicle the manager knows: registered, of a mission, or awaited by a pending start (a
        fleet given with a start registers its vehicles only once they answered)."""
        return codename in self.codename_iris or any(codename in w.vehicles for w in list(self.waits))

    def journal_iris(self) -> Mapping[str, str]:
        """codename → IRI to journal a report with: the registry's, and those of the vehicles a
        pending start waits for (its fleet names them before they join the registry). A report
        journaled with its IRI is named so in the graph live and in a replay after a crash alike;
        one journaled without is named by whatever the writer knows when it writes it."""
        pending = {c: i for w in self.waits for c, i in w.codenames.items() if c not in self.codename_iris}
        return {**self.codename_iris, **pending} if pending else self.codename_iris

    def busy(self, vehicle: Vehicle) -> str | None:
        """The mission (active, or a pending start) ``vehicle`` is in, else None."""
        return self.vehicle_mission.get(vehicle.codename) or next(
            (w.mission_id for w in self.waits if w.mission_id and vehicle.iri in w.vehicle_iris), None
        )
