"""Core SHACL property shapes, compiled: one Oxigraph query per (node shape, property shape) pair.

pySHACL 0.40 evaluates each shape for each focus node in Python over rdflib (about 0.1 ms per pair:
10 ms of a 62-action start, 1.4 s at 10,000 actions, plus the copy of the data graph it needs). The
plan shapes' property constraints are simple — cardinality, class, datatype, length — so
:func:`compile_shapes` takes each property shape that uses only those (:data:`_PARAMETERS`) and runs
it as one query over every focus node at once; the rest of the shapes stay with pySHACL. The results
are those pySHACL gives (the same focus, shape, component, path, value and message: a test compares
them on every test plan), the value checks written as pySHACL 0.40 writes them.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from datetime import date, datetime, time
from decimal import Decimal
from typing import Any

import pyoxigraph as ox
from pyshacl.rdfutil.compare import compare_literal
from rdflib import BNode, Graph, Literal, URIRef
from rdflib.term import Node

from mtrr_kg import vocab as V
from mtrr_kg.validation.data import DataGraph
from mtrr_kg.validation.report import SH, Result

RDFS_COMMENT = URIRef("http://www.w3.org/2000/01/rdf-schema#comment")

#: What a compiled property shape may say; a shape saying anything else stays with pySHACL.
_PARAMETERS = frozenset(
    {
        V.RDF.type,
        RDFS_COMMENT,
        SH.path,
        SH.message,
        SH.severity,
        SH.name,
        SH.description,
        SH.minCount,
        SH.maxCount,
        SH["class"],
        SH.datatype,
        SH.minLength,
        SH.maxLength,
        SH.pattern,
        SH.nodeKind,
        SH.minInclusive,
        SH.maxInclusive,
        SH.minExclusive,
        SH.maxExclusive,
    }
)
#: The value-range components: parameter, component, and whether a comparison result passes.
_RANGES: tuple[tuple[URIRef, str, Callable[[int], bool]], ...] = (
    (SH.minInclusive, "MinInclusiveConstraintComponent", lambda c: c >= 0),
    (SH.maxInclusive, "MaxInclusiveConstraintComponent", lambda c: c <= 0),
    (SH.minExclusive, "MinExclusiveConstraintComponent", lambda c: c > 0),
    (SH.maxExclusive, "MaxExclusiveConstraintComponent", lambda c: c < 0),
)
#: sh:nodeKind → the rdflib term classes it admits.
_KINDS: dict[URIRef, tuple[type, ...]] = {
    SH.IRI: (URIRef,),
    SH.BlankNode: (BNode,),
    SH.Literal: (Literal,),
    SH.BlankNodeOrIRI: (BNode, URIRef),
    SH.BlankNodeOrLiteral: (BNode, Literal),
    SH.IRIOrLiteral: (URIRef, Literal),
}
#: What a node shape whose property shapes are compiled may say (its own sh:sparql runs apart).
_NODE_PARAMETERS = frozenset({V.RDF.type, RDFS_COMMENT, SH.targetClass, SH.property, SH.sparql, SH.name})


@dataclass(frozen=True)
class PropertyCheck:
    """One property shape on the focus nodes of one node shape (its ``sh:targetClass`` instances)."""

    shape: URIRef
    targets: tuple[URIRef, ...]
    path: URIRef
    message: str
    severity: URIRef
    min_count: int | None
    max_count: int | None
    classes: tuple[URIRef, ...]
    datatype: URIRef | None
    min_length: int | None
    max_length: int | None = None
    pattern: re.Pattern[str] | None = None
    node_kind: tuple[type, ...] | None = None
    ranges: tuple[tuple[str, Literal, Callable[[int], bool]], ...] = ()


def compile_shapes(full: Graph) -> tuple[tuple[PropertyCheck, ...], Graph]:
    """The property shapes of ``full`` that compile, and the shapes graph left for pySHACL (``full``
    without the ``sh:property`` links to the compiled shapes)."""
    checks: list[PropertyCheck] = []
    links: list[tuple[Node, Node]] = []
    for node_shape, prop in sorted(full.subject_objects(SH.property)):
        check = _compile(full, node_shape, prop)
        if check is not None:
            checks.append(check)
            links.append((node_shape, prop))
    rest = Graph()
    rest += full
    for node_shape, prop in links:
        rest.remove((node_shape, SH.property, prop))
    return tuple(checks), rest


def _int(full: Graph, node: Node, prop: URIRef) -> int | None:
    value = full.value(node, prop)
    return int(value) if isinstance(value, Literal) else None


def _compile(full: Graph, node_shape: Node, prop: Node) -> PropertyCheck | None:
    """``prop`` on ``node_shape`` as a check, or None when pySHACL must run it."""
    if not isinstance(prop, URIRef) or not isinstance(node_shape, URIRef):
        return None
    if {p for p, _ in full.predicate_objects(prop)} - _PARAMETERS:
        return None
    if {p for p, _ in full.predicate_objects(node_shape)} - _NODE_PARAMETERS:
        return None
    # Referenced only through sh:property (never sh:node, sh:and, …), from node shapes that compile.
    if {p for _, p in full.subject_predicates(prop)} != {SH.property}:
        return None
    path = full.value(prop, SH.path)
    messages = list(full.objects(prop, SH.message))
    targets = tuple(sorted(t for t in full.objects(node_shape, SH.targetClass) if isinstance(t, URIRef)))
    if not isinstance(path, URIRef) or len(messages) != 1 or not targets:
        return None
    if any(len(list(full.objects(prop, p))) > 1 for p in _PARAMETERS - {V.RDF.type, RDFS_COMMENT}):
        return None
    pattern, kind = full.value(prop, SH.pattern), full.value(prop, SH.nodeKind)
    if kind is not None and kind not in _KINDS:
        return None
    ranges = tuple(
        (component, bound, passes)
        for param, component, passes in _RANGES
        for bound in full.objects(prop, param)
        if isinstance(bound, Literal)
    )
    datatype = full.value(prop, SH.datatype)
    severity = full.value(prop, SH.severity) or SH.Violation
    return PropertyCheck(
        shape=prop,
        targets=targets,
        path=path,
        message=str(messages[0]),
        severity=URIRef(str(severity)),
        min_count=_int(full, prop, SH.minCount),
        max_count=_int(full, prop, SH.maxCount),
        classes=tuple(sorted(c for c in full.objects(prop, SH["class"]) if isinstance(c, URIRef))),
        datatype=datatype if isinstance(datatype, URIRef) else None,
        min_length=_int(full, prop, SH.minLength),
        max_length=_int(full, prop, SH.maxLength),
        # As pySHACL compiles it (no sh:flags: a shape with flags is not compiled).
        pattern=None if pattern is None else re.compile(_pattern_text(pattern)),
        node_kind=None if kind is None else _KINDS[URIRef(str(kind))],
        ranges=ranges,
    )


def _pattern_text(pattern: Node) -> str:
    value = pattern.value if isinstance(pattern, Literal) else None
    return str(value) if value is not None and len(str(value)) > 1 else str(pattern)


_VALUES = """
PREFIX rdf: <http://www.w3.org/1999/02/22-rdf-syntax-ns#>
PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
SELECT DISTINCT ?this ?value ?target ?path WHERE {
    ?this rdf:type/rdfs:subClassOf* ?target .
    OPTIONAL { ?this ?path ?value }
}
"""

_INSTANCES = """
PREFIX rdf: <http://www.w3.org/1999/02/22-rdf-syntax-ns#>
PREFIX rdfs: <http://www.w3.org/2000/01/rdf-schema#>
SELECT DISTINCT ?node ?class WHERE { ?node rdf:type/rdfs:subClassOf* ?class }
"""


def run_checks(data: DataGraph, checks: Iterable[PropertyCheck]) -> list[Result]:
    """The results of ``checks`` on ``data``, as pySHACL reports them."""
    store = data.store()
    instances: dict[URIRef, set[Node]] = {}
    results: list[Result] = []
    for check in checks:
        values: dict[Any, set[Any]] = {}
        path = check.path
        for target in check.targets:
            bind: dict[ox.Variable, Any] = {
                ox.Variable("target"): ox.NamedNode(target),
                ox.Variable("path"): ox.NamedNode(path),
            }
            for row in store.query(_VALUES, substitutions=bind):  # type: ignore[union-attr]
                found = values.setdefault(row["this"], set())
                if row["value"] is not None:
                    found.add(row["value"])
        for cls in check.classes:
            if cls not in instances:
                rows = store.query(_INSTANCES, substitutions={ox.Variable("class"): ox.NamedNode(cls)})
                instances[cls] = {data.term(r["node"]) for r in rows}  # type: ignore[union-attr]
        for focus, nodes in values.items():
            subject = data.term(focus)
            results += _findings(check, subject, _input_values(data, subject, path, nodes), instances)
    return results


def _input_values(data: DataGraph, focus: Node, path: URIRef, nodes: set[Any]) -> set[Node]:
    """The value nodes as the input holds them (what pySHACL counts and reports): the store's
    own, unless it changed one (a canonical literal) — then the input's, looked up."""
    exact = {data.exact(v) for v in nodes}
    if None in exact:
        return set(data.graph.objects(focus, path))
    return {t for t in exact if t is not None}


def _findings(
    check: PropertyCheck, focus: Node, nodes: set[Node], instances: dict[URIRef, set[Node]]
) -> list[Result]:
    out: list[Result] = []

    def result(component: str, value: Node | None = None) -> None:
        out.append(
            Result(
                focus=focus,
                message=check.message,
                shape=check.shape,
                constraint=None,
                component=SH[component],
                severity=check.severity,
                path=check.path,
                value=value,
            )
        )

    if check.min_count is not None and len(nodes) < check.min_count:
        result("MinCountConstraintComponent")
    if check.max_count is not None and len(nodes) > check.max_count:
        result("MaxCountConstraintComponent")
    for cls in check.classes:
        for v in nodes:
            if v not in instances[cls]:  # a literal is an instance of no class
                result("ClassConstraintComponent", v)
    for v in nodes:
        for component in _value_failures(check, v):
            result(component, v)
    return out


def _value_failures(check: PropertyCheck, term: Node) -> list[str]:
    """The value-based components ``term`` fails, as pySHACL 0.40 decides each."""
    failed = []
    if check.datatype is not None and not _datatype_matches(term, check.datatype):
        failed.append("DatatypeConstraintComponent")
    if check.node_kind is not None and not isinstance(term, check.node_kind):
        failed.append("NodeKindConstraintComponent")
    # A blank node passes no length or pattern (but a minimum length of 0).
    text = None if isinstance(term, BNode) else _as_string(term)
    if check.min_length and (text is None or len(text) < check.min_length):
        failed.append("MinLengthConstraintComponent")
    if check.max_length is not None and (text is None or len(text) > check.max_length):
        failed.append("MaxLengthConstraintComponent")
    if check.pattern is not None and (text is None or not check.pattern.search(text)):
        failed.append("PatternConstraintComponent")
    failed += [component for component, bound, passes in check.ranges if not _in_range(term, bound, passes)]
    return failed


def _as_string(term: Node) -> str:
    if (
        isinstance(term, Literal)
        and term.value is not None
        and term.datatype in (None, V.RDF.langString, _XSD_STRING)
    ):
        return str(term.value)
    return str(term)


def _in_range(term: Node, bound: Literal, passes: Callable[[int], bool]) -> bool:
    """A value-range comparison as pySHACL 0.40 makes it: literals only, a string against a string
    only, and a comparison rdflib cannot make fails."""
    if not isinstance(term, Literal):
        return False
    if isinstance(term.value, str) != isinstance(bound.value, str):
        return False
    try:
        return passes(compare_literal(term, bound))  # type: ignore[no-untyped-call]
    except (TypeError, NotImplementedError):  # values pySHACL cannot order (it raises these): not in range
        return False


_XSD = "http://www.w3.org/2001/XMLSchema#"
_XSD_STRING = URIRef(_XSD + "string")
_PYTHON_TYPES: dict[str, type | tuple[type, ...]] = {
    _XSD + "string": (str, bytes),
    _XSD + "integer": int,
    _XSD + "float": float,
    _XSD + "decimal": Decimal,
    _XSD + "boolean": bool,
    _XSD + "date": date,
    _XSD + "time": time,
    _XSD + "dateTime": datetime,
}


def _datatype_matches(term: Node, datatype: URIRef) -> bool:
    """sh:datatype as pySHACL 0.40 decides it: the literal has that datatype and is not ill-typed
    (a plain literal is an xsd:string); rdfs:Literal matches every literal."""
    if not isinstance(term, Literal):
        return False
    if term.datatype == datatype:
        if getattr(term, "ill_typed", None) is True:
            return False
        return _actual(term, datatype)
    if datatype == V.RDFS.Literal:
        return True
    if datatype == V.RDFS.Datatype and term.datatype:
        return True
    if term.datatype is None and term.language is None and str(datatype) == _XSD + "string":
        return _actual(term, datatype)
    if datatype == V.RDF.langString and term.language:
        return _actual(term, datatype)
    return False


def _actual(term: Literal, datatype: URIRef) -> bool:
    if datatype == V.RDF.langString:
        return isinstance(term.value, (str, bytes))
    wanted = _PYTHON_TYPES.get(str(datatype))
    # pySHACL checks the Python value of the datatypes it knows and passes any other.
    return True if wanted is None else isinstance(term.value, wanted)
