"""Plan and fleet validation: SHACL shapes, geometry checks and mission preconditions, explained.

What is checked lives in ``shapes/`` (plan.ttl, fleet.ttl) and in the ontology (which capabilities
and vehicle classes a task type needs); this package runs it and explains the outcome in plan terms.

* :mod:`~mtrr_kg.validation.data` — the data graph (plan, fleet, ontology extract), kept in parts: an
  rdflib union view and one Oxigraph copy, nothing copied twice.
* :mod:`~mtrr_kg.validation.shacl` — the shapes: the SPARQL constraints and (:mod:`~mtrr_kg.validation.core`)
  the simple core property shapes on Oxigraph, the rest of core SHACL in pySHACL.
* :mod:`~mtrr_kg.validation.geometry` — WKT parses, the area is a polygon, targets inside it (shapely).
* :mod:`~mtrr_kg.validation.order` — ``mtrr:dependsOn`` and the vehicles' sequence order never
  deadlock; the cross-vehicle dependencies a full-mode mission refuses.
* :mod:`~mtrr_kg.validation.preconditions` — from the manager's state: mission id unused, vehicles free.
* :mod:`~mtrr_kg.validation.report` — every finding becomes a :class:`Problem` and a
  ``sh:ValidationResult`` in the report graph.
"""

from __future__ import annotations

from rdflib import Graph

from mtrr_kg.validation.data import DataGraph, gc_paused
from mtrr_kg.validation.geometry import geometry_checks
from mtrr_kg.validation.order import cross_vehicle_dependencies, dependency_order_checks
from mtrr_kg.validation.preconditions import PreconditionState, precondition_checks
from mtrr_kg.validation.report import MTRRSH, SH, Problem, ValidationReport, report_of
from mtrr_kg.validation.shacl import ontology_extract, run_shapes, shapes_of

__all__ = [
    "MTRRSH",
    "SH",
    "PreconditionState",
    "Problem",
    "ValidationReport",
    "cross_vehicle_dependencies",
    "plan_data_graph",
    "validate_fleet",
    "validate_plan",
]

#: The SHACL run, looked up here at each validation (not bound at import) so tests can patch it.
_run_shapes = run_shapes

_PLAN_SHAPES = ("plan.ttl", "fleet.ttl")
_FLEET_SHAPES = ("fleet.ttl",)


def plan_data_graph(plan: Graph, fleet: Graph | None = None) -> Graph:
    """The data graph the shapes run on: the ontology extract, the fleet and the plan (a new graph;
    the inputs are not modified)."""
    data = Graph()
    data += ontology_extract()
    if fleet is not None:
        data += fleet
    data += plan
    return data


def validate_plan(
    plan: Graph, fleet: Graph | None = None, *, state: PreconditionState | None = None
) -> ValidationReport:
    """Validate a mission plan against the shapes, the fleet and (optionally) the manager's state.

    Args:
        plan: the plan graph (one ``mtrr:Mission`` with its ``mtrr:MissionPlan`` and actions).
        fleet: the fleet description; without it, the plan itself must describe its vehicles.
        state: the manager's state for the start preconditions (mission id unused, vehicles free).

    Returns:
        The report; ``conforms`` is false when any violation was found. Never raises on bad plan
        content: every problem is reported.
    """
    with gc_paused():
        # The parts side by side, not copied into one graph (data.py); the code checks read the union.
        view = DataGraph([plan] if fleet is None else [plan, fleet], ontology_extract())
        results = _run_shapes(view, shapes_of(_PLAN_SHAPES))
        data = view.graph
        results += geometry_checks(data)
        results += dependency_order_checks(data)
        if state is not None:
            results += precondition_checks(data, state)
        return report_of(data, results)


def validate_fleet(fleet: Graph) -> ValidationReport:
    """Validate a fleet description: codenames (one, unique), maxDepth (decimal ≥ 0), capabilities."""
    view = DataGraph([fleet], ontology_extract())
    return report_of(view.graph, _run_shapes(view, shapes_of(_FLEET_SHAPES)))
