"""What changed since the event rules last ran: the vehicles and missions an evaluation must revisit.

The rules of :mod:`mtrr_kg.inference` read each vehicle's current state (``mtrr:currentState``) and
each mission's task states and reports. Re-reading all of them at every evaluation costs time in
proportion to the fleet (about 0.5 s at 1,000 vehicles on the disk store, ``benchmarks/results/
inference.md``), though between two evaluations a second apart most of it has not moved. The
:class:`ChangeTracker` names what has to be read again:

- a vehicle is *dirty* when it has never been evaluated, when a message from it arrived since its last
  evaluation (``MissionScope.heard``: the manager's arrival times), when it was last read less than
  ``settle`` seconds after its last arrival (the graph writer may not have written that message yet
  when the rules ran: the vehicle is read again at the first evaluation ``settle`` seconds or more
  after the arrival; this assumes the writer lags the intake by less than that), when the caller names it
  (``changed``), or always when the scope gives no arrival times (a library caller: nothing tells
  what moved, so everything is read);
- a vehicle's *tasks* are dirty when its virtual vehicle is new to the tracker, or when its task
  cursor or states changed and they were not read ``settle`` seconds or more after that change (a
  dispatch, a COMPLETED, a plan change; the writer may lag). Its reports (task FAILED, critical
  events) are read again when its state or its tasks are.

Every ``refresh`` seconds (default 60) a mission is read whole again: this bounds how long a graph
that fell further behind than ``settle`` (a writer retrying through a store outage, a long
``--flush-interval``) can leave a change unread.

Conditions that only depend on the clock (LostContact, TaskOverdue) are tested at every evaluation
from inputs kept by the engine; only those inputs are read again when their vehicle or mission is
dirty.

:func:`restricted` binds a rule query's ``?vehicle`` to a set of vehicles, as an inline VALUES block
of checked, serialized terms (never text formatting of values): the store evaluates the rule from
those vehicles only. :func:`bound_rule` keeps each rule's text bound to its mission's parameters.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from datetime import datetime
from functools import lru_cache

from rdflib import URIRef

from mtrr_kg.errors import QueryError
from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.queries import load_query
from mtrr_kg.store.binding import bind_into_where, top_groups
from mtrr_kg.store.terms import check_variable, sparql_term

__all__ = ["ChangeTracker", "Dirty", "bound_rule", "restricted"]


@dataclass(frozen=True)
class Dirty:
    """What one evaluation of one mission must read again: ``vehicles`` (IRIs) for the rules over
    their current state and reports, ``tasks`` (IRIs) for the rules over their tasks and reports."""

    vehicles: frozenset[str]
    tasks: frozenset[str]

    @property
    def reports(self) -> frozenset[str]:
        """The vehicles whose reports are read again (a report arrives, or moves a task)."""
        return self.vehicles | self.tasks


@dataclass
class _Seen:
    """What the tracker remembers of one (mission, vehicle)."""

    heard: datetime | None = None  # its last arrival
    read: datetime | None = None  # when its state was last read
    plan: tuple[object, ...] = ()  # its virtual vehicle's task cursor and states
    moved: datetime | None = None  # when that last changed
    plan_read: datetime | None = None  # when its tasks were last read


def _settled(read: datetime | None, since: datetime | None, settle: float) -> bool:
    return read is not None and since is not None and (read - since).total_seconds() >= settle


@dataclass
class ChangeTracker:
    """Remembers, per (mission, vehicle), what the last evaluations saw; see the module docstring.

    ``settle`` is in seconds. Not thread-safe on its own: the inference engine calls it under its lock.
    """

    settle: float = 5.0
    refresh: float = 60.0
    _seen: dict[tuple[str, str], _Seen] = field(default_factory=dict)
    _full: dict[str, datetime] = field(default_factory=dict)  # mission → when everything was last read

    def dirty(
        self,
        mission_id: str,
        vehicles: Mapping[str, VirtualVehicle],
        heard: Mapping[str, datetime] | None,
        now: datetime,
        changed: Iterable[str] = (),
    ) -> Dirty:
        """What of ``mission_id`` to read again at ``now``, and note it as read."""
        named = set(changed)
        last_full = self._full.get(mission_id)
        if last_full is None or (now - last_full).total_seconds() >= self.refresh:
            # Everything, now and then: bounds how long a graph that fell behind by more than the
            # settle time (a writer retrying through a store outage) can leave a state unread.
            named.update(vehicles)
            self._full[mission_id] = now
            for seen in (self._seen.get((mission_id, iri)) for iri in vehicles):
                if seen is not None:
                    seen.plan_read = None
        state: set[str] = set()
        tasks: set[str] = set()
        for iri, vv in vehicles.items():
            seen = self._seen.get((mission_id, iri))
            if seen is None:
                seen = self._seen[(mission_id, iri)] = _Seen()
            arrived = heard.get(iri) if heard is not None else None
            if arrived is not None and arrived != seen.heard:
                seen.heard, seen.read = arrived, None
            unsettled = seen.heard is not None and not _settled(seen.read, seen.heard, self.settle)
            if heard is None or iri in named or seen.read is None or unsettled:
                state.add(iri)
                seen.read = now
            try:
                states = tuple(vv.states.values())
                plan: tuple[object, ...] = (vv.cursor, vv.dispatched, vv.plan_state, states)
            except RuntimeError:  # replanned meanwhile (the rules run outside the manager's lock)
                plan = (object(),)  # unlike anything seen: its tasks are read again
            if plan != seen.plan or seen.moved is None:
                seen.plan, seen.moved, seen.plan_read = plan, now, None
            if seen.plan_read is None or not _settled(seen.plan_read, seen.moved, self.settle):
                tasks.add(iri)
                seen.plan_read = now
        return Dirty(frozenset(state), frozenset(tasks))

    def forget(self, mission_id: str) -> None:
        """Drop what is remembered of a mission (it ended: it is never evaluated again)."""
        self._full.pop(mission_id, None)
        for key in [k for k in self._seen if k[0] == mission_id]:
            del self._seen[key]


@lru_cache(maxsize=256)
def bound_rule(name: str, params: tuple[tuple[str, object], ...]) -> str:
    """The text of rule ``queries/rules/{name}.rq`` with ``params`` bound by the stores' own checked
    serializer (:func:`mtrr_kg.store.binding.bind_into_where`, as every back end binds).

    Cached: a mission's rules are bound with the same graphs and thresholds at every evaluation, and
    lexing a query text to bind it costs more than the store takes to answer a small restricted one.
    Raises QueryError for a value that does not fit its declared type.
    """
    query = load_query(f"rules/{name}")
    return bind_into_where(query.text, query.bind(**dict(params)))


def restricted(text: str, variable: str, iris: Iterable[str]) -> str:
    """``text`` (a SELECT) with ``?variable`` bound to ``iris`` by an inline VALUES block at the start
    of its top-level WHERE group (every IRI checked and serialized by :mod:`mtrr_kg.store.terms`).

    The variable must occur in that group's basic patterns (not only under OPTIONAL), as the rule
    queries' ``?vehicle`` does; the answers are then those of the whole query for these IRIs only.
    Raises QueryError for a bad IRI or variable, or a text without a WHERE group.
    """
    name = check_variable(variable)
    terms = " ".join(sparql_term(URIRef(iri)) for iri in sorted(set(iris)))
    opened = _where(text)
    if opened is None:
        raise QueryError(f"no WHERE group to restrict ?{name} in")
    return f"{text[: opened + 1]} VALUES ?{name} {{ {terms} }} {text[opened + 1 :]}"


@lru_cache(maxsize=64)
def _where(text: str) -> int | None:
    # Cached: the rule texts are few and fixed, and lexing one costs more than the store's lookup.
    groups = [g for g in top_groups(text) if g[2].split()[-1:] == ["WHERE"]]
    return groups[0][0] if groups else None
