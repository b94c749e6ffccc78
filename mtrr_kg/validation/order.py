"""The dependency-order check: ``mtrr:dependsOn`` and the vehicles' sequence order never deadlock.

Each vehicle runs its high-level actions in sequence order, so A (vehicle 1) depending on D
(vehicle 2) while D's vehicle must first do C, which depends on B after A on vehicle 1, never starts.
Cycles of ``mtrr:dependsOn`` alone are the shapes' (``mtrrsh:DependsOnAcyclic``); this check finds a
cycle through the vehicles' order, one finding per plan.

It also holds :func:`cross_vehicle_dependencies`, what a full-mode mission refuses.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable, Mapping
from graphlib import CycleError, TopologicalSorter

from rdflib import Graph, Literal
from rdflib.term import Node

from mtrr_kg import vocab as V
from mtrr_kg.model import Action
from mtrr_kg.revisions import standing_versions
from mtrr_kg.validation.report import Result, code_check, curie

#: Action → the actions that must be done before it starts.
_Order = dict[Node, set[Node]]


def dependency_order_checks(data: Graph) -> list[Result]:
    """One ``mtrrsh:DependencyOrderAcyclic`` finding when ``mtrr:dependsOn`` and the vehicles'
    sequence order form a cycle (none when ``mtrr:dependsOn`` alone does: the shapes report that)."""
    order = _vehicle_order(data)
    deps = _add_dependencies(data, order)
    if not deps or _cycle(deps) is not None:
        return []
    cycle = _cycle(order)
    if cycle is None:
        return []
    names = " → ".join(curie(str(n)) for n in reversed(cycle))
    return [
        code_check(
            "DependencyOrderAcyclic",
            cycle[0],
            (
                "its vehicle would wait forever: mtrr:dependsOn and the vehicles' sequence order "
                f"form a cycle ({names}), so the mission could never finish"
            ),
            path=V.dependsOn,
        )
    ]


def _withdrawn(data: Graph, action: Node) -> bool:
    """Withdrawn by a plan change: no longer in its vehicle's order, its dependencies void."""
    return (action, V.PROV.wasInvalidatedBy, None) in data


def _vehicle_order(data: Graph) -> _Order:
    """Each standing high-level action after the one before it in its vehicle's sequence."""
    by_vehicle: dict[Node, list[tuple[int, str, Node]]] = {}
    for action in data.subjects(V.RDF.type, V.HighLevelAction):
        if _withdrawn(data, action):
            continue
        vehicle, seq = data.value(action, V.assignedTo), data.value(action, V.sequence)
        if vehicle is None or not isinstance(seq, Literal):
            continue
        try:
            by_vehicle.setdefault(vehicle, []).append((int(seq.toPython()), str(action), action))
        except (TypeError, ValueError):
            continue
    order: _Order = {}
    for actions in by_vehicle.values():
        actions.sort()
        for (_, _, before), (_, _, after) in itertools.pairwise(actions):
            order.setdefault(after, set()).add(before)
    return order


def _add_dependencies(data: Graph, order: _Order) -> _Order:
    """Add to ``order`` each standing action's dependencies (between high-level actions, through the
    versions that stand for a changed dependency); return those dependency edges alone."""

    def high(action: Node) -> Node:
        parent = data.value(action, V.parentAction)
        return parent if parent is not None else action

    deps: _Order = {}
    for action, dependency in data.subject_objects(V.dependsOn):
        if _withdrawn(data, action):
            continue
        a = high(action)
        for d in {high(t) for t in standing_versions(data, dependency)} | {high(dependency)}:
            if a != d and not _withdrawn(data, d):
                order.setdefault(a, set()).add(d)
                deps.setdefault(a, set()).add(d)
    return deps


def _cycle(edges: _Order) -> list[Node] | None:
    """A cycle of ``edges`` as graphlib reports it (first node repeated last), or None."""
    try:
        tuple(TopologicalSorter(edges).static_order())
    except CycleError as exc:
        cycle: list[Node] = exc.args[1]
        return cycle
    return None


def cross_vehicle_dependencies(
    actions: Iterable[Action], owner: Mapping[str, str]
) -> list[tuple[Action, str]]:
    """The ``(action, dependency)`` pairs where ``dependency`` belongs to another vehicle.

    ``owner`` maps action IRIs to their vehicle's IRI; a dependency it does not know counts as the
    action's own vehicle's. A mission in full mode sends each vehicle its whole plan at once and cannot
    hold a task back, so it refuses such pairs (at the start and on a plan change).
    """
    return [(a, d) for a in actions for d in a.depends_on if owner.get(d, a.vehicle) != a.vehicle]
