"""Records the history hands out (reads); reports come back as the model's own records."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any

from mtrr_kg.model import EventReport, MissionState, Task, TaskStatusReport


@dataclass(frozen=True)
class MissionRecord:
    """One mission as recorded: ``vehicles`` maps each assigned vehicle's IRI to its codename."""

    id: str
    iri: str
    plan_iri: str
    mode: str  # "task" | "full"
    state: MissionState
    plan_text: str
    vehicles: Mapping[str, str]
    created: datetime
    updated: datetime
    reason: str | None = None

    @property
    def mission_id(self) -> str:
        """The mission id (same as ``id``; named like :attr:`Mission.mission_id`)."""
        return self.id


@dataclass(frozen=True)
class DispatchRecord:
    """A task sent to a vehicle, at ``time``."""

    mission_id: str
    vehicle_iri: str
    task: Task
    time: datetime


@dataclass(frozen=True)
class StatusRecord:
    """A task status report as received, whether the manager accepted it, and why not."""

    report: TaskStatusReport
    accepted: bool
    note: str | None = None


@dataclass(frozen=True)
class EventRecord:
    """A vehicle event report and the mission it was attributed to (None outside any mission)."""

    report: EventReport
    mission_id: str | None


@dataclass(frozen=True)
class TimingRecord:
    """How long one step (``sub``) of one activity (``activity``, e.g. ``start``) took, in ms.

    ``count`` > 1 when the row aggregates that many occurrences (``ms`` is then their total).
    """

    mission_id: str | None
    activity: str
    sub: str
    ms: float
    time: datetime
    count: int = 1


@dataclass(frozen=True)
class StateChange:
    """One entry of a mission's or task's state-change log."""

    state: str
    time: datetime
    action_iri: str | None = None
    reason: str | None = None


@dataclass(frozen=True)
class PlanChangeRecord:
    """One change applied to a running mission's plan (a reassignment or an edit), as recorded.

    ``removed`` and ``added`` are N-Triples of the mission graph's plan; applying the records of a
    mission in ``number`` order to the plan as started gives the plan as it runs.
    """

    mission_id: str
    number: int
    kind: str  # "reassign" | "edit"
    agent: str  # "manager" | "operator"
    time: datetime
    detail: Mapping[str, Any]
    removed: str
    added: str


@dataclass(frozen=True)
class JournalEntry:
    """One entry of the graph journal: ``seq`` is global and increasing, ``payload`` per ``kind``.

    See :mod:`mtrr_kg.store.history.journal` for the kinds and their payloads.
    """

    seq: int
    kind: str
    mission_id: str | None
    payload: list[Any] = field(default_factory=list)
