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
- a mission is *dirty* when it is new to the tracker, when one of its vehicles is dirty, or when its
  virtual vehicles' task cursors or states changed and it was not read ``settle`` seconds or more
  after that change (a dispatch the manager made on its own: start, skip, replace; the writer may lag).

Conditions that only depend on the clock (LostContact, TaskOverdue) are tested at every evaluation
from inputs kept by the engine; only those inputs are read again when their vehicle or mission is
dirty.

:func:`restricted` binds a rule query's ``?vehicle`` to a set of vehicles, as an inline VALUES block
of checked, serialized terms (never text formatting of values): the store evaluates the rule from
those vehicles only.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace
from datetime import datetime

from rdflib import URIRef

from mtrr_kg.errors import QueryError
from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.queries import NamedQuery
from mtrr_kg.store.terms import _top_groups, check_variable, sparql_term

__all__ = ["ChangeTracker", "Dirty", "restricted"]


@dataclass(frozen=True)
class Dirty:
    """What one evaluation of one mission must read again: ``vehicles`` (IRIs) for the state rules,
    ``mission`` True for the rules over its task states and reports."""

    vehicles: frozenset[str]
    mission: bool


@dataclass
class ChangeTracker:
    """Remembers, per mission, what the last evaluation saw; see the module docstring.

    ``settle`` is in seconds. Not thread-safe on its own: the inference engine calls it under its lock.
    """

    settle: float = 5.0
    _heard: dict[tuple[str, str], datetime] = field(default_factory=dict)
    _plans: dict[str, tuple[object, ...]] = field(default_factory=dict)
    _seen: set[tuple[str, str]] = field(default_factory=set)
    _moved: dict[str, datetime] = field(default_factory=dict)  # mission → when its plan state last moved
    _read: dict[tuple[str, str], datetime] = field(default_factory=dict)  # → when last read
    _mission_read: dict[str, datetime] = field(default_factory=dict)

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
        out: set[str] = set()
        for iri in vehicles:
            key = (mission_id, iri)
            if heard is None or key not in self._seen or iri in named:
                out.add(iri)
                continue
            arrived = heard.get(iri)
            if arrived is None:
                continue
            read = self._read.get(key)
            if (
                self._heard.get(key) != arrived
                or read is None
                or (read - arrived).total_seconds() < self.settle
            ):
                out.add(iri)
        for iri in vehicles:
            self._seen.add((mission_id, iri))
            if heard is not None and (arrived := heard.get(iri)) is not None:
                self._heard[(mission_id, iri)] = arrived
        for iri in out:
            self._read[(mission_id, iri)] = now
        plan = tuple(
            (iri, vv.cursor, vv.dispatched, vv.plan_state, tuple(vv.states.values()))
            for iri, vv in sorted(vehicles.items())
        )
        if self._plans.get(mission_id) != plan:
            self._plans[mission_id] = plan
            self._moved[mission_id] = now
        moved = self._moved.get(mission_id)
        last = self._mission_read.get(mission_id)
        again = bool(out) or moved is None or last is None or (last - moved).total_seconds() < self.settle
        if again:
            self._mission_read[mission_id] = now
        return Dirty(frozenset(out), again)

    def forget(self, mission_id: str) -> None:
        """Drop what is remembered of a mission (it ended: it is never evaluated again)."""
        self._plans.pop(mission_id, None)
        self._moved.pop(mission_id, None)
        self._mission_read.pop(mission_id, None)
        for key in [k for k in self._seen if k[0] == mission_id]:
            self._seen.discard(key)
            self._heard.pop(key, None)
            self._read.pop(key, None)


def restricted(query: NamedQuery, variable: str, iris: Iterable[str]) -> NamedQuery:
    """``query`` with ``?variable`` bound to ``iris`` by an inline VALUES block at the start of its
    top-level WHERE group (every IRI checked and serialized by :mod:`mtrr_kg.store.terms`).

    The variable must occur in that group's basic patterns (not only under OPTIONAL), as the rule
    queries' ``?vehicle`` does; the answers are then those of the whole query for these IRIs only.
    Raises QueryError for a bad IRI or a query without a WHERE group.
    """
    name = check_variable(variable)
    terms = " ".join(sparql_term(URIRef(iri)) for iri in sorted(set(iris)))
    groups = [g for g in _top_groups(query.text) if g[2].split()[-1:] == ["WHERE"]]
    if not groups:
        raise QueryError(f"query {query.name!r} has no WHERE group to restrict ?{name} in")
    opened = groups[0][0]
    text = f"{query.text[: opened + 1]} VALUES ?{name} {{ {terms} }} {query.text[opened + 1 :]}"
    return replace(query, text=text)
