"""The fleet registry: which vehicles the manager knows, and whether each one is reachable now.

The registry's descriptions live in the fleet named graph (``vocab.FLEET_GRAPH``); the manager
reloads them from there on start-up (:func:`read_fleet_graph`). Availability is kept in memory by
:class:`AvailabilityTracker`, a pure, steppable state machine driven by the manager's clock:

- **available**: a state vector, task status or event from the vehicle arrived within the
  freshness window;
- **stale**: nothing arrived within the window (or nothing ever did, since the manager started);
- **unreachable**: the manager asked for a fresh state (``REPORT_STATE``) and no answer came within
  the request timeout. It stays unreachable until the vehicle is heard from again.

Mirrors section 4.2.1 of the SWARMs paper: before dispatching a mission, the MTRR checks that each
assigned vehicle's status is fresh and, if not, asks the vehicle for an update.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import datetime, timedelta
from enum import StrEnum
from typing import Any, Literal

from rdflib import Graph, URIRef

from mtrr_kg import vocab
from mtrr_kg.errors import ConfigError
from mtrr_kg.model import Vehicle
from mtrr_kg.protocol import format_time
from mtrr_kg.queries import run_query, run_update
from mtrr_kg.store.base import GraphStore

OnUnavailable = Literal["refuse", "drop"]

#: The ``mission`` field of a REPORT_STATE request made outside any mission (``fleet status
#: --refresh`` of a vehicle in no active mission); the control schema needs a non-empty string.
NO_MISSION = "-"


class Availability(StrEnum):
    """Whether the manager may count on a vehicle now (see the module docstring)."""

    AVAILABLE = "available"
    STALE = "stale"
    UNREACHABLE = "unreachable"


@dataclass(frozen=True)
class AvailabilityPolicy:
    """How a start checks its vehicles.

    Args:
        freshness: seconds within which a message from a vehicle makes it available.
        request_timeout: seconds a start (and ``fleet status --refresh``) waits for the answer to a
            ``REPORT_STATE`` request before the vehicle is unreachable.
        on_unavailable: ``refuse`` the mission (default) or ``drop`` the vehicle: the mission starts
            without it (its actions are SKIPPED) and the operator is notified.

    Raises:
        ConfigError: a window or timeout that is not positive, or an unknown policy.
    """

    freshness: float = 60.0
    request_timeout: float = 5.0
    on_unavailable: OnUnavailable = "refuse"

    def __post_init__(self) -> None:
        if not self.freshness > 0:
            raise ConfigError(f"availability freshness {self.freshness} s: must be > 0")
        if not self.request_timeout > 0:
            raise ConfigError(f"availability request timeout {self.request_timeout} s: must be > 0")
        if self.on_unavailable not in ("refuse", "drop"):
            raise ConfigError(f"availability policy {self.on_unavailable!r}: must be 'refuse' or 'drop'")


@dataclass
class Contact:
    """What the manager knows of one vehicle's reachability."""

    codename: str
    state: Availability = Availability.STALE
    last_seen: datetime | None = None  # manager time of the last message from the vehicle
    #: Manager time of the last message that arrived in this run (``seen``), None when only
    #: remembered from a previous run: LostContact counts silence from arrivals it observed.
    arrived: datetime | None = None
    asked_at: datetime | None = None  # an outstanding REPORT_STATE request, if any


@dataclass(frozen=True)
class Transition:
    """A vehicle changed availability (the manager notifies ``vehicle_<after>``)."""

    codename: str
    before: Availability
    after: Availability
    last_seen: datetime | None


class AvailabilityTracker:
    """Availability of every vehicle, by the manager's clock. Pure and not thread-safe: the manager
    calls it under its lock, with the time it read from its clock.

    ``seen`` (a message arrived) and ``asked`` (a request was sent) record facts; ``tick`` turns the
    passing of time into transitions (available → stale, asked → unreachable); ``state`` evaluates a
    vehicle at a given time without changing anything.
    """

    def __init__(self, policy: AvailabilityPolicy | None = None) -> None:
        self.policy = policy or AvailabilityPolicy()
        self.contacts: dict[str, Contact] = {}

    @property
    def freshness(self) -> timedelta:
        return timedelta(seconds=self.policy.freshness)

    @property
    def request_timeout(self) -> timedelta:
        return timedelta(seconds=self.policy.request_timeout)

    def contact(self, codename: str) -> Contact:
        """The vehicle's contact record (created stale, never seen, on first use)."""
        c = self.contacts.get(codename)
        if c is None:
            c = self.contacts[codename] = Contact(codename)
        return c

    def state(self, codename: str, now: datetime) -> Availability:
        """The vehicle's availability at ``now`` (no side effect)."""
        c = self.contacts.get(codename)
        if c is None:
            return Availability.STALE
        return self._evaluate(c, now)

    def _evaluate(self, c: Contact, now: datetime) -> Availability:
        if c.last_seen is not None and now - c.last_seen <= self.freshness:
            return Availability.AVAILABLE
        if c.asked_at is not None and now - c.asked_at >= self.request_timeout:
            return Availability.UNREACHABLE
        if c.state is Availability.UNREACHABLE:
            return Availability.UNREACHABLE  # until it is heard from again
        return Availability.STALE

    def seen(self, codename: str, now: datetime) -> Transition | None:
        """A message from ``codename`` arrived at ``now``: it is available. Returns the transition,
        or None when it was available already."""
        c = self.contact(codename)
        c.last_seen = c.arrived = now
        c.asked_at = None
        return self._move(c, Availability.AVAILABLE)

    def remember(self, codename: str, last_seen: datetime, now: datetime) -> None:
        """Seed what a previous run knew (after a restart): ``codename`` was last heard from at
        ``last_seen``. Never moves a later contact back, and raises no transition: the vehicle is
        simply available until the freshness window since then has passed."""
        c = self.contact(codename)
        if c.last_seen is None or c.last_seen < last_seen:
            c.last_seen = last_seen
            c.state = self._evaluate(c, now)

    def asked(self, codename: str, now: datetime) -> None:
        """A ``REPORT_STATE`` request was sent to ``codename`` at ``now`` (its timeout starts; a
        request already outstanding keeps its earlier start)."""
        c = self.contact(codename)
        if c.asked_at is None:
            c.asked_at = now

    def deadline(self, codename: str) -> datetime | None:
        """When the vehicle's outstanding request times out, or None without one."""
        c = self.contacts.get(codename)
        return None if c is None or c.asked_at is None else c.asked_at + self.request_timeout

    def tick(self, now: datetime) -> list[Transition]:
        """Apply the passing of time: returns every vehicle whose availability changed, by codename."""
        out: list[Transition] = []
        for codename in sorted(self.contacts):
            c = self.contacts[codename]
            after = self._evaluate(c, now)
            if after is Availability.UNREACHABLE:
                c.asked_at = None  # the request is over: it timed out
            t = self._move(c, after)
            if t is not None:
                out.append(t)
        return out

    @staticmethod
    def _move(c: Contact, after: Availability) -> Transition | None:
        if c.state is after:
            return None
        before, c.state = c.state, after
        return Transition(c.codename, before, after, c.last_seen)


# ---------------------------------------------------------------------- the registry in the graph
def read_fleet_graph(store: GraphStore) -> Graph:
    """The vehicle descriptions stored in the fleet graph (current-state pointers left out)."""
    result = run_query(store, "registry/vehicle-descriptions", fleetGraph=vocab.FLEET_GRAPH)
    if not isinstance(result, Graph):  # the query is a CONSTRUCT: anything else is a bug
        raise TypeError("registry/vehicle-descriptions did not return a graph")
    return result


def remove_description(store: GraphStore, vehicle_iri: str) -> None:
    """Delete everything the fleet graph says about ``vehicle_iri``."""
    run_update(store, "registry/remove-vehicle", fleetGraph=vocab.FLEET_GRAPH, vehicle=URIRef(vehicle_iri))


def planning_level(vehicle: Vehicle) -> Literal["high", "low"]:
    """The level a vehicle receives: high-level actions when it plans onboard, else low-level ones
    (the rule of ``queries/dispatch/vehicle-plans.rq``)."""
    return "high" if str(vocab.OnboardPlanning) in vehicle.capabilities else "low"


def _local(iri: str) -> str:
    return iri.rsplit("#", 1)[-1].rsplit("/", 1)[-1]


def vehicle_row(
    vehicle: Vehicle, state: Availability, contact: Contact | None, mission: str | None
) -> dict[str, Any]:
    """One registry entry as JSON-ready data (``mtrr fleet list/show/status``)."""
    last = contact.last_seen if contact is not None else None
    return {
        "codename": vehicle.codename,
        "iri": vehicle.iri,
        "type": vehicle.kind,
        "label": vehicle.label,
        "capabilities": sorted(_local(c) for c in vehicle.capabilities),
        "max_depth": vehicle.max_depth,
        "level": planning_level(vehicle),
        "last_seen": None if last is None else format_time(last),
        "availability": state.value,
        "mission": mission,
    }


def codenames(vehicles: Iterable[Vehicle]) -> list[str]:
    """Sorted codenames (for messages)."""
    return sorted(v.codename for v in vehicles)
