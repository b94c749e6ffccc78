"""Running the shapes: SPARQL constraints and simple property shapes on Oxigraph, the rest in pySHACL.

The data graph is the plan, the fleet and a small extract of the ontology (class hierarchy,
individuals' types, task type requirements), kept in parts (validation/data.py). The property shapes
that use only cardinality, class, datatype and length run compiled (validation/core.py: one query per
shape over every focus node); the other core constraints run in pySHACL. The shapes'
SPARQL constraints (``sh:sparql``) run on an in-memory Oxigraph copy of the same data graph, with
``$this`` pre-bound through query substitutions: they are standard SHACL-SPARQL and any engine gives
the same results (a test checks this against pySHACL on every test plan); pySHACL 0.40 re-parses each
query per focus node with rdflib, which costs over 100 ms per plan where Oxigraph takes about 5 ms.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import cache
from typing import Any

import pyoxigraph as ox
import pyshacl
from rdflib import Graph, URIRef
from rdflib.term import Node

from mtrr_kg import vocab as V
from mtrr_kg.resources import ontology_dir, shapes_dir
from mtrr_kg.validation.core import PropertyCheck, compile_shapes, run_checks
from mtrr_kg.validation.data import DataGraph
from mtrr_kg.validation.report import MTRRSH, SH, Result


@cache
def _ontology() -> Graph:
    g = Graph()
    for name in ("mtrr.ttl", "imports.ttl"):
        g.parse(ontology_dir() / name, format="turtle")
    return g


@cache
def ontology_extract() -> Graph:
    """The part of the ontology the shapes need as data: named-class hierarchy, the types of named
    individuals (capabilities, task types, states) and the task types' requirements. The whole
    ontology (about 800 triples) would double the data graph of a large plan for no benefit."""
    out = Graph()
    for s, p, o in _ontology():
        if not isinstance(s, URIRef) or not isinstance(o, URIRef):
            continue
        if (
            p == V.RDFS.subClassOf
            or p in (V.requiresCapability, V.requiresVehicleClass)
            or (p == V.RDF.type and str(o).startswith(V.MTRR_NS))
        ):
            out.add((s, p, o))
    return out


@dataclass(frozen=True)
class SparqlConstraint:
    shape: URIRef
    constraint: URIRef
    target_class: URIRef
    query: str
    message: str
    severity: URIRef


@dataclass(frozen=True)
class Shapes:
    core: Graph | None  # the shapes pySHACL runs: neither compiled nor SPARQL (None: nothing left)
    sparql: tuple[SparqlConstraint, ...]  # run on Oxigraph
    compiled: tuple[PropertyCheck, ...] = ()  # core property shapes run on Oxigraph (validation/core.py)


@cache
def shapes_of(names: tuple[str, ...]) -> Shapes:
    """The shapes files, split into SPARQL constraints and compiled core property shapes (both run on
    Oxigraph) and the core shapes left for pySHACL.

    The split supports what the mtrr-kg shapes use, and the tests hold them to it: SPARQL
    constraints are named nodes with one ``sh:select`` projecting ``$this`` and one ``sh:message``,
    on shapes targeted by ``sh:targetClass``; prefixes come from ``sh:declare``.
    """
    full = Graph()
    for name in names:
        full.parse(shapes_dir() / name, format="turtle")
    prefixes = "".join(
        f"PREFIX {decl_prefix}: <{decl_ns}>\n"
        for decl_prefix, decl_ns in sorted(
            {
                (str(p), str(n))
                for d in full.objects(None, SH.declare)
                for p in full.objects(d, SH.prefix)
                for n in full.objects(d, SH.namespace)
            }
        )
    )
    constraints = []
    for shape, constraint in full.subject_objects(SH.sparql):
        assert isinstance(shape, URIRef) and isinstance(constraint, URIRef), "shapes use named constraints"
        severity = full.value(shape, SH.severity) or SH.Violation
        for target in full.objects(shape, SH.targetClass):
            constraints.append(
                SparqlConstraint(
                    shape=shape,
                    constraint=constraint,
                    target_class=URIRef(str(target)),
                    query=prefixes + str(full.value(constraint, SH.select)),
                    message=str(full.value(constraint, SH.message) or ""),
                    severity=URIRef(str(severity)),
                )
            )
    compiled, rest = compile_shapes(full)
    rest.remove((None, SH.sparql, None))
    constraints.sort(key=lambda c: str(c.constraint))
    # pySHACL runs only if some shape still has a constraint for it.
    left = any(True for _ in rest.subject_objects(SH.property)) or any(
        True for s in rest.subjects(V.RDF.type, SH.NodeShape) if _own_constraints(rest, s)
    )
    return Shapes(core=rest if left else None, sparql=tuple(constraints), compiled=compiled)


_NOT_CONSTRAINTS = frozenset({V.RDF.type, SH.targetClass, SH.property, SH.name, SH.description})


def _own_constraints(shapes: Graph, node_shape: Node) -> bool:
    return any(
        p not in _NOT_CONSTRAINTS and not str(p).startswith("http://www.w3.org/2000/01/rdf-schema#")
        for p, _ in shapes.predicate_objects(node_shape)
    )


def run_shapes(data: DataGraph, shapes: Shapes) -> list[Result]:
    """Every finding of ``shapes`` on ``data``: compiled and SPARQL constraints on Oxigraph, the
    rest in pySHACL (over the union view: nothing is copied).

    Raises:
        InputError: a triple or term RDF does not allow (which rdflib's parser let through).
    """
    store = data.store()  # first: refuses input Oxigraph cannot hold before any engine runs
    results: list[Result] = run_checks(data, shapes.compiled)
    if shapes.core is not None:
        conforms, report, _ = pyshacl.validate(
            data.graph, shacl_graph=shapes.core, inference="none", advanced=False, allow_warnings=False
        )
        if not conforms:
            for r in report.subjects(V.RDF.type, SH.ValidationResult):
                shape = report.value(r, SH.sourceShape)
                results.append(
                    Result(
                        focus=report.value(r, SH.focusNode),
                        message=str(report.value(r, SH.resultMessage) or ""),
                        shape=shape if isinstance(shape, URIRef) else URIRef(f"{MTRRSH}anonymous"),
                        constraint=None,
                        component=report.value(r, SH.sourceConstraintComponent),
                        severity=report.value(r, SH.resultSeverity) or SH.Violation,
                        path=report.value(r, SH.resultPath),
                        value=report.value(r, SH.value),
                    )
                )
    if shapes.sparql:
        results += _run_sparql(data, store, shapes.sparql)
    return results


_FOCUS_QUERY = """
PREFIX rdf: <http://www.w3.org/1999/02/22-rdf-syntax-ns#>
PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
SELECT DISTINCT ?class ?focus WHERE { ?focus rdf:type/rdfs:subClassOf* ?class }
"""


def _run_sparql(data: DataGraph, store: ox.Store, constraints: Iterable[SparqlConstraint]) -> list[Result]:
    results: list[Result] = []
    focus_cache: dict[URIRef, list[Any]] = {}
    this = ox.Variable("this")
    for c in constraints:
        if c.target_class not in focus_cache:
            solutions = store.query(
                _FOCUS_QUERY, substitutions={ox.Variable("class"): ox.NamedNode(c.target_class)}
            )
            focus_cache[c.target_class] = [s["focus"] for s in solutions]  # type: ignore[union-attr]
        for focus in focus_cache[c.target_class]:
            solutions = store.query(c.query, substitutions={this: focus})
            seen: set[tuple[Any, ...]] = set()
            for solution in solutions:  # type: ignore[union-attr]
                bound = {v.value: solution[v] for v in solutions.variables if solution[v] is not None}  # type: ignore[union-attr]
                key = tuple(sorted((k, str(t)) for k, t in bound.items()))
                if key in seen:
                    continue
                seen.add(key)
                value = bound.get("value")
                path = bound.get("path")
                results.append(
                    Result(
                        focus=data.term(bound.get("this", focus)),
                        message=_fill(c.message, bound),
                        shape=c.shape,
                        constraint=c.constraint,
                        component=SH.SPARQLConstraintComponent,
                        severity=c.severity,
                        path=None if path is None else data.term(path),
                        value=None if value is None else data.term(value),
                    )
                )
    return results


def _fill(template: str, bound: Mapping[str, Any]) -> str:
    """Substitute ``{?var}`` / ``{$var}`` in a sh:message with the solution's values (SHACL 5.3.2)."""
    out = template
    for name, term in bound.items():
        text = term.value if hasattr(term, "value") else str(term)
        out = out.replace(f"{{?{name}}}", text).replace(f"{{${name}}}", text)
    return out
