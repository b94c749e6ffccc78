"""What the rules produce: inferred events, their changes, the thresholds, and their graph terms."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Literal as TypingLiteral

from rdflib import Literal, URIRef

from mtrr_kg import vocab
from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.model import Mission
from mtrr_kg.store.base import Quad

Severity = TypingLiteral["info", "warning", "critical"]

#: Severity of each event class (the operator's display orders by it).
SEVERITY: dict[str, Severity] = {
    "LowBattery": "warning",
    "OutOfOperatingArea": "critical",
    "DepthLimitExceeded": "critical",
    "LostContact": "critical",
    "TaskOverdue": "warning",
    "PlumeDetected": "info",
    "VehicleUnableToFulfill": "critical",
}


@dataclass(frozen=True)
class InferenceConfig:
    """Thresholds of the rules; per-vehicle values in the fleet graph take precedence where noted.

    Attributes:
        battery_threshold: percent; LowBattery below it (``mtrr:batteryThreshold`` per vehicle).
        contact_timeout: seconds without a state vector before LostContact (``mtrr:contactTimeout``).
        overdue_factor: a task is overdue past ``factor × expected + overdue_slack`` seconds.
        overdue_slack: seconds added to the expected duration (turns, dives, acoustic delays).
        default_speed: m/s, for tasks whose action gives no speed.
        salinity_background: PSU, the water outside any plume.
        salinity_anomaly: PSU; PlumeDetected when the salinity differs from the background by this much.
        settle: seconds after a vehicle's last arrival (or a change of a mission's task states) during
            which an incremental evaluation still reads it again: the graph writer may lag the intake
            (:mod:`mtrr_kg.rule_changes`).
        refresh: seconds between two evaluations that read every vehicle of a mission again whatever
            changed (bounds the staleness left by a graph that fell further behind than ``settle``).
    """

    battery_threshold: float = 20.0
    contact_timeout: float = 120.0
    overdue_factor: float = 2.0
    overdue_slack: float = 60.0
    default_speed: float = 1.0
    salinity_background: float = 33.0
    salinity_anomaly: float = 1.0
    settle: float = 5.0
    refresh: float = 60.0


@dataclass(frozen=True)
class MissionScope:
    """What the engine evaluates of one mission: its plan record and its vehicles' plan controllers
    (vehicle IRI → virtual vehicle). ``active`` is False once the mission is over: its open events are
    then cleared after a last pass of the report rules (a FAILED task that ended the mission).

    ``heard`` is vehicle IRI → when the last message from it *arrived*, on the evaluating clock (the
    manager's registry): LostContact measures silence from it, so a vehicle's own clock, ahead or
    behind, never delays or hastens the event. A vehicle absent from it has not been heard since the
    mission was first evaluated. None (a library caller without arrival times) falls back on the time
    of the vehicle's current state vector, never later than the evaluation's ``now``."""

    mission: Mission
    vehicles: Mapping[str, VirtualVehicle]
    active: bool = True
    heard: Mapping[str, datetime] | None = None


@dataclass(frozen=True)
class InferredEvent:
    """An inferred event as the engine holds it (and as ``mtrr events`` shows it)."""

    iri: str
    cls: str  # local name of the class, a key of vocab.INFERRED_EVENT_CLASSES
    mission_id: str
    vehicle_iri: str
    vehicle: str  # codename
    time: datetime
    severity: Severity
    description: str
    evidence: tuple[str, ...] = ()
    cleared: datetime | None = None

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.mission_id, self.vehicle_iri, self.cls)


@dataclass(frozen=True)
class EventChange:
    """One outcome of an evaluation: an event raised (``kind`` ``raised``) or cleared."""

    kind: TypingLiteral["raised", "cleared"]
    event: InferredEvent
    reason: str | None = None  # why a clearing happened, when not because the condition stopped


@dataclass(frozen=True)
class Finding:
    """What a rule found holding: a description for the operator and the evidence IRIs."""

    description: str
    evidence: tuple[str, ...]


def event_quads(event: InferredEvent, mission_iri: str) -> list[Quad]:
    g = vocab.mission_graph(event.mission_id)
    s = URIRef(event.iri)
    quads: list[Quad] = [
        (s, vocab.RDF.type, vocab.INFERRED_EVENT_CLASSES[event.cls], g),
        (s, vocab.aboutVehicle, URIRef(event.vehicle_iri), g),
        (s, vocab.inMission, URIRef(mission_iri), g),
        (s, vocab.time, Literal(event.time.astimezone(UTC)), g),
        (s, vocab.severity, Literal(event.severity), g),
        (s, vocab.description, Literal(event.description), g),
    ]
    quads.extend((s, vocab.PROV.wasDerivedFrom, URIRef(e), g) for e in event.evidence)
    return quads


def clear_quad(event: InferredEvent) -> Quad:
    assert event.cleared is not None
    return (
        URIRef(event.iri),
        vocab.clearedAt,
        Literal(event.cleared.astimezone(UTC)),
        vocab.mission_graph(event.mission_id),
    )
