"""Running the shapes: core SHACL in pySHACL, the shapes' SPARQL constraints on Oxigraph.

The data graph is the plan, the fleet and a small extract of the ontology (class hierarchy,
individuals' types, task type requirements). Core SHACL constraints run in pySHACL. The shapes'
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
from rdflib import BNode, Graph, Literal, URIRef
from rdflib.term import Node

from mtrr_kg import vocab as V
from mtrr_kg.errors import InputError
from mtrr_kg.resources import ontology_dir, shapes_dir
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
    core: Graph  # the shapes without their sh:sparql constraints (run by pySHACL)
    sparql: tuple[SparqlConstraint, ...]  # run on Oxigraph


@cache
def shapes_of(names: tuple[str, ...]) -> Shapes:
    """The shapes files, split into core shapes (for pySHACL) and SPARQL constraints (for Oxigraph).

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
    core = Graph()
    core += full
    core.remove((None, SH.sparql, None))
    constraints.sort(key=lambda c: str(c.constraint))
    return Shapes(core=core, sparql=tuple(constraints))


def run_shapes(data: Graph, shapes: Shapes) -> list[Result]:
    results: list[Result] = []
    conforms, report, _ = pyshacl.validate(
        data, shacl_graph=shapes.core, inference="none", advanced=False, allow_warnings=False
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
        results += _run_sparql(_to_oxigraph(data), shapes.sparql)
    return results


def _ox_term(term: Node) -> ox.NamedNode | ox.BlankNode | ox.Literal:
    if isinstance(term, URIRef):
        try:
            return ox.NamedNode(str(term))
        except ValueError as exc:
            # rdflib's Turtle parser lets some invalid IRIs through (spaces, '<'); refuse the input here
            # instead of failing with a bare ValueError (found by the plan fuzzer).
            raise InputError(f"invalid IRI <{term}> in the RDF input: {exc}") from None
    if isinstance(term, BNode):
        return ox.BlankNode(str(term))
    assert isinstance(term, Literal)
    try:
        if term.language:
            return ox.Literal(str(term), language=term.language)
        if term.datatype is not None:
            return ox.Literal(str(term), datatype=ox.NamedNode(str(term.datatype)))
    except ValueError as exc:
        # The same leniency for datatype IRIs and language tags (found by the plan fuzzer).
        raise InputError(f"invalid literal {term.n3()} in the RDF input: {exc}") from None
    return ox.Literal(str(term))


def _rdflib_term(term: Any) -> Node:
    if isinstance(term, ox.NamedNode):
        return URIRef(term.value)
    if isinstance(term, ox.BlankNode):
        return BNode(term.value)
    if term.language:
        return Literal(term.value, lang=term.language)
    return Literal(term.value, datatype=URIRef(term.datatype.value))


def _to_oxigraph(data: Graph) -> ox.Store:
    store = ox.Store()
    convert: dict[Node, Any] = {}

    def term(t: Node) -> Any:
        # The same IRIs recur on every triple (predicates, vehicles): convert each term once.
        found = convert.get(t)
        if found is None:
            found = convert[t] = _ox_term(t)
        return found

    quads = []
    for s, p, o in data:
        if isinstance(s, Literal) or not isinstance(p, URIRef):
            # rdflib's Turtle parser accepts a literal in the predicate position (`[ "x" "y" ]`), which
            # RDF does not: refuse the input with the offending triple (found by the plan fuzzer).
            raise InputError(
                f"invalid triple in the RDF input: {s.n3()} {p.n3()} {o.n3()} "
                "(a subject is an IRI or a blank node, a predicate an IRI)"
            )
        quads.append(ox.Quad(term(s), term(p), term(o)))
    store.bulk_extend(quads)
    return store


_FOCUS_QUERY = """
PREFIX rdf: <http://www.w3.org/1999/02/22-rdf-syntax-ns#>
PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
SELECT DISTINCT ?class ?focus WHERE { ?focus rdf:type/rdfs:subClassOf* ?class }
"""


def _run_sparql(store: ox.Store, constraints: Iterable[SparqlConstraint]) -> list[Result]:
    results: list[Result] = []
    focus_cache: dict[URIRef, list[Any]] = {}
    this = ox.Variable("this")
    for c in constraints:
        if c.target_class not in focus_cache:
            solutions = store.query(
                _FOCUS_QUERY, substitutions={ox.Variable("class"): _ox_term(c.target_class)}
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
                        focus=_rdflib_term(bound.get("this", focus)),
                        message=_fill(c.message, bound),
                        shape=c.shape,
                        constraint=c.constraint,
                        component=SH.SPARQLConstraintComponent,
                        severity=c.severity,
                        path=None if path is None else _rdflib_term(path),
                        value=None if value is None else _rdflib_term(value),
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
