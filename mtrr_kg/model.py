"""Plain typed records of the domain: missions, actions, vehicles, assignments and reports.

These are what the core (plan, fleet, manager) works with; RDF lives at the edges (plan.py turns a
plan graph into these, the store layer turns reports into triples). Records are immutable; IRIs are
kept as plain strings so that records serialize and compare cheaply.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from enum import StrEnum
from typing import Any, Literal

Level = Literal["high", "low"]


class TaskStatus(StrEnum):
    """Status a vehicle reports for a task (the wire values)."""

    RUNNING = "RUNNING"
    COMPLETED = "COMPLETED"
    FAILED = "FAILED"
    ABORTED = "ABORTED"


class MissionState(StrEnum):
    """Lifecycle of a mission in the manager."""

    ACTIVE = "ACTIVE"
    PAUSED = "PAUSED"
    #: Final states (mtrr_kg/outcome.py): every vehicle's work done; some done, the rest aborted
    #: or dropped; aborted (by the operator, or every plan aborted); a task failed, not recovered.
    COMPLETED = "COMPLETED"
    PARTIAL = "PARTIAL"
    ABORTED = "ABORTED"
    FAILED = "FAILED"

    @property
    def is_active(self) -> bool:
        """Active and paused missions hold their vehicles."""
        return self in (MissionState.ACTIVE, MissionState.PAUSED)


class TaskState(StrEnum):
    """Lifecycle of one task (an action as dispatched to one vehicle)."""

    PENDING = "PENDING"
    DISPATCHED = "DISPATCHED"
    RUNNING = "RUNNING"
    COMPLETED = "COMPLETED"
    FAILED = "FAILED"
    ABORTED = "ABORTED"
    SKIPPED = "SKIPPED"

    @property
    def is_final(self) -> bool:
        return self in (TaskState.COMPLETED, TaskState.FAILED, TaskState.ABORTED, TaskState.SKIPPED)


@dataclass(frozen=True)
class Vehicle:
    """A vehicle of the fleet, as described in fleet RDF."""

    iri: str
    codename: str
    kind: str  # local name of its most specific class: "AUV", "USV", …
    capabilities: frozenset[str] = frozenset()  # capability IRIs
    max_depth: float | None = None
    label: str | None = None


@dataclass(frozen=True)
class Action:
    """One action of a mission plan."""

    iri: str
    level: Level
    task_type: str  # local name of the task type individual: "SURVEY", "GOTO_WAYPOINT", …
    vehicle: str  # IRI of the assignee
    sequence: int
    parent: str | None = None  # IRI of the high-level action a low-level one decomposes
    target_wkt: str | None = None
    speed: float | None = None
    depth: float | None = None
    altitude: float | None = None
    depends_on: tuple[str, ...] = ()  # IRIs of actions (any vehicle) that must complete first

    def params(self) -> dict[str, Any]:
        """The task parameters sent on the wire (only those that are set)."""
        out: dict[str, Any] = {}
        if self.target_wkt is not None:
            out["target"] = self.target_wkt
        for name in ("speed", "depth", "altitude"):
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        if self.parent is not None:
            out["parent"] = self.parent
        return out


@dataclass(frozen=True)
class Mission:
    """A mission plan as received: id, assigned vehicles, geometry and actions."""

    iri: str
    mission_id: str
    plan_iri: str
    vehicles: tuple[str, ...]  # vehicle IRIs
    actions: tuple[Action, ...]
    reference_wkt: str | None = None
    area_wkt: str | None = None

    def actions_of(self, vehicle_iri: str) -> list[Action]:
        return [a for a in self.actions if a.vehicle == vehicle_iri]


@dataclass(frozen=True)
class Task:
    """One unit of dispatch: an action as it is sent to a vehicle (``mtrr/vehicles/{v}/tasks``)."""

    mission_id: str
    task: str  # the action IRI; vehicles echo it in their status reports
    type: str
    level: Level
    seq: int  # 1-based position in the vehicle's dispatch order
    params: Mapping[str, Any] = field(default_factory=dict)

    def to_wire(self) -> dict[str, Any]:
        return {
            "mission": self.mission_id,
            "task": self.task,
            "type": self.type,
            "level": self.level,
            "seq": self.seq,
            "params": dict(self.params),
        }


@dataclass(frozen=True)
class TaskStatusReport:
    vehicle: str  # codename
    mission: str
    task: str
    status: TaskStatus
    time: datetime
    msg_id: str
    progress: float | None = None


@dataclass(frozen=True)
class StateVector:
    vehicle: str  # codename
    time: datetime
    lat: float
    lon: float
    depth: float
    altitude: float
    speed: float
    heading: float
    msg_id: str
    battery: float | None = None
    salinity: float | None = None
    temperature: float | None = None


@dataclass(frozen=True)
class EventReport:
    vehicle: str  # codename
    time: datetime
    type: str
    severity: Literal["info", "warning", "critical"]
    description: str
    msg_id: str


@dataclass(frozen=True)
class Notification:
    """A message to the operator (``mtrr/operator/notifications``)."""

    time: datetime
    mission: str | None
    vehicle: str | None
    kind: str
    detail: Mapping[str, Any] = field(default_factory=dict)
