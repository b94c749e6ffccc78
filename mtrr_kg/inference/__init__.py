"""Reasoner-driven events: rules over the vehicles' current state and the mission graphs.

Each rule is a named query in ``queries/rules/`` evaluated per mission with bound parameters; where a
condition is geometric or compares with the manager's clock, the query returns the facts and a small
predicate here finishes the test (shapely for the operating area; seconds since the last report; the
duration expected from distance and speed). Rules read the ``mtrr:currentState`` pointer and the
mission's plan and task states, never the history of observations, so their cost per evaluation grows
with the number of vehicles, not of vectors (``benchmarks/bench_inference.py``).

State. An ongoing condition is one *open* event per (mission, vehicle, event class): it is raised
once, when the condition starts to hold, and cleared once (``mtrr:clearedAt``) when it stops, or when
its vehicle's plan or its mission ends. Open events live in the graph, so a restarted engine reads
them back (``queries/rules/open-events.rq``) and does not raise them again.

Graph layout of an inferred event, in the mission's named graph::

    <event> a mtrr:LowBattery ;                  # one class of vocab.INFERRED_EVENT_CLASSES
        mtrr:aboutVehicle <vehicle> ; mtrr:inMission <mission> ;
        mtrr:time "…"^^xsd:dateTime ; mtrr:severity "warning" ; mtrr:description "…" ;
        prov:wasDerivedFrom <state vector | status report | dispatch | area> ;
        mtrr:clearedAt "…"^^xsd:dateTime .        # once the condition ended

``<event>`` is ``data_iri("inferred", mission id, codename, class, raise time)``.

Modules: :mod:`~mtrr_kg.inference.events` (what the rules produce, the thresholds, the graph terms),
:mod:`~mtrr_kg.inference.engine` (the evaluation and the open-event state),
:mod:`~mtrr_kg.inference.measures` (numbers, times, geometry and expected durations).
"""

from __future__ import annotations

from mtrr_kg.event_listing import EventRow, events_from_graph, events_from_history
from mtrr_kg.inference.engine import InferenceEngine
from mtrr_kg.inference.events import (
    SEVERITY,
    EventChange,
    InferenceConfig,
    InferredEvent,
    MissionScope,
    Severity,
)

__all__ = [
    "SEVERITY",
    "EventChange",
    "EventRow",
    "InferenceConfig",
    "InferenceEngine",
    "InferredEvent",
    "MissionScope",
    "Severity",
    "events_from_graph",
    "events_from_history",
]
