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

from collections.abc import Iterable
from dataclasses import dataclass
from datetime import date, datetime, time
from decimal import Decimal
from typing import Any

import pyoxigraph as ox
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
    }
)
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
    single = (SH.minCount, SH.maxCount, SH.datatype, SH.minLength)
    if any(len(list(full.objects(prop, p))) > 1 for p in single):
        return None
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
    )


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
    instances: dict[URIRef, set[Any]] = {}
    results: list[Result] = []
    for check in checks:
        values: dict[Any, set[Any]] = {}
        path = check.path
        for target in check.targets:
            bind: dict[ox.Variable, Any] = {
                ox.Variable("target"): ox.NamedNode(target),
                ox.Variable("path"): ox.NamedNode(path),
            }
            solutions = store.query(_VALUES, substitutions=bind)
            for row in solutions:  # type: ignore[union-attr]
                found = values.setdefault(row["this"], set())
                if row["value"] is not None:
                    found.add(row["value"])
        for cls in check.classes:
            if cls not in instances:
                rows = store.query(_INSTANCES, substitutions={ox.Variable("class"): ox.NamedNode(cls)})
                instances[cls] = {r["node"] for r in rows}  # type: ignore[union-attr]
        for focus, nodes in values.items():
            results += _findings(data, check, focus, nodes, instances)
    return results


def _findings(
    data: DataGraph, check: PropertyCheck, focus: Any, nodes: set[Any], instances: dict[URIRef, set[Any]]
) -> list[Result]:
    out: list[Result] = []

    def result(component: str, value: Any | None = None) -> None:
        out.append(
            Result(
                focus=data.term(focus),
                message=check.message,
                shape=check.shape,
                constraint=None,
                component=SH[component],
                severity=check.severity,
                path=check.path,
                value=None if value is None else data.term(value),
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
        term = data.term(v)
        if check.datatype is not None and not _datatype_matches(term, check.datatype):
            result("DatatypeConstraintComponent", v)
        # A minimum of 0 always passes; a blank node never passes a positive one.
        if check.min_length and (isinstance(term, BNode) or len(str(term)) < check.min_length):
            result("MinLengthConstraintComponent", v)
    return out


_XSD = "http://www.w3.org/2001/XMLSchema#"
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
