"""Capability reasoning: the vehicle classes the ontology defines by axioms, materialized on the fleet.

``mtrr:PlanningVehicle`` is defined, not asserted (``ontology/mtrr.ttl``)::

    mtrr:PlanningVehicle ≡ mtrr:Vehicle ⊓ ∃mtrr:hasCapability.{mtrr:OnboardPlanning}

so whether a vehicle is one is a consequence of its description. The manager stores each vehicle's
description in the fleet graph together with the class memberships an OWL 2 RL reasoner derives from
it (:func:`vehicle_classes`), and the dispatch query reads ``?vehicle a mtrr:PlanningVehicle`` rather
than re-stating the axiom as a graph pattern. A fleet may bring its own axioms too (``ex:Explorer
rdfs:subClassOf mtrr:PlanningVehicle``): the reasoner sees the description with them.

Cost. Reasoning over the whole ontology with owlrl took 1.4 s for the four trial vehicles on the
development machine; the reasoner is therefore run over the *vehicle module* of the ontology only
(:func:`vehicle_module`: the axioms of the classes whose definitions mention ``mtrr:Vehicle``, 38
triples) plus the descriptions. With that, the Rust reasoner ``reasonable`` takes about 2–4 ms and
owlrl (a dependency already) about 200 ms. The ``auto`` choice uses ``reasonable`` when installed.
"""

from __future__ import annotations

from collections.abc import Iterable
from functools import cache
from typing import Literal

from rdflib import BNode, Graph, URIRef
from rdflib.term import Node

from mtrr_kg import vocab
from mtrr_kg.resources import ontology_dir

__all__ = ["Reasoner", "available_reasoner", "class_axioms", "vehicle_classes", "vehicle_module"]

Reasoner = Literal["auto", "owlrl", "reasonable"]


def _describe(graph: Graph, node: Node, out: Graph) -> None:
    # Concise bounded description: the node's triples and, recursively, those of its blank objects
    # (class expressions and RDF lists are blank-node trees).
    for p, o in graph.predicate_objects(node):
        out.add((node, p, o))
        if isinstance(o, BNode):
            _describe(graph, o, out)


@cache
def _ontology() -> Graph:
    graph = Graph()
    graph.parse(ontology_dir() / "mtrr.ttl", format="turtle")
    return graph


@cache
def vehicle_module() -> Graph:
    """The ontology's axioms about kinds of vehicle: every named class whose description mentions
    ``mtrr:Vehicle`` or, transitively, such a class (``PlanningVehicle``, ``LegacyVehicle``, ``AUV``,
    ``USV``), with their class expressions. Read once; callers must not modify it."""
    onto = _ontology()
    descriptions: dict[URIRef, Graph] = {}
    for cls in set(onto.subjects(vocab.RDF.type, vocab.OWL.Class)):
        if isinstance(cls, URIRef):
            descriptions[cls] = Graph()
            _describe(onto, cls, descriptions[cls])
    selected: set[URIRef] = {URIRef(vocab.Vehicle)}
    grew = True
    while grew:
        grew = False
        for cls, desc in descriptions.items():
            if cls not in selected and any(o in selected for o in desc.objects()):
                selected.add(cls)
                grew = True
    module = Graph()
    for cls in selected:
        if cls in descriptions:
            for triple in descriptions[cls]:
                module.add(triple)
    return module


def available_reasoner() -> Literal["owlrl", "reasonable"]:
    """``reasonable`` when that package is installed, else ``owlrl``."""
    try:
        import reasonable  # type: ignore[import-untyped,import-not-found,unused-ignore]  # noqa: F401
    except ImportError:
        return "owlrl"
    return "reasonable"


def _closure(graph: Graph, reasoner: Literal["owlrl", "reasonable"]) -> Iterable[tuple[Node, Node, Node]]:
    if reasoner == "reasonable":
        import reasonable  # type: ignore[import-untyped,import-not-found,unused-ignore]

        engine = reasonable.PyReasoner()
        engine.from_graph(graph)
        return [tuple(t) for t in engine.reason()]
    import owlrl

    expanded = Graph()
    for triple in graph:
        expanded.add(triple)
    owlrl.DeductiveClosure(owlrl.OWLRL_Semantics).expand(expanded)
    return list(expanded)


def class_axioms(graph: Graph) -> Graph:
    """The class axioms a fleet file brings (``ex:Explorer rdfs:subClassOf mtrr:PlanningVehicle``):
    the descriptions of the IRIs it declares as classes or relates by ``rdfs:subClassOf`` /
    ``owl:equivalentClass``, with their class expressions."""
    out = Graph()
    classes = {s for s in graph.subjects(vocab.RDF.type, vocab.OWL.Class) if isinstance(s, URIRef)}
    for prop in (vocab.RDFS.subClassOf, vocab.OWL.equivalentClass):
        classes.update(s for s in graph.subjects(prop, None) if isinstance(s, URIRef))
    for cls in classes:
        _describe(graph, cls, out)
    return out


def vehicle_classes(
    descriptions: Graph, *, axioms: Graph | None = None, reasoner: Reasoner = "auto"
) -> Graph:
    """The ``(vehicle rdf:type class)`` triples an OWL 2 RL reasoner derives from ``descriptions``
    (vehicle descriptions, possibly with the fleet's own axioms), the class axioms of ``axioms`` (the
    fleet file they came from: :func:`class_axioms`) and the ontology's vehicle module, that
    ``descriptions`` does not already assert.

    Only memberships of named vehicles (IRIs typed ``mtrr:Vehicle`` in the closure) in named classes
    of the ``mtrr:`` namespace, or of a class the descriptions themselves declare, are returned: the
    closure's other consequences (``owl:Thing``, axiomatic triples, classes of the alignment) stay out
    of the fleet graph. Pure: neither argument is modified.
    """
    engine = available_reasoner() if reasoner == "auto" else reasoner
    data = Graph()
    for triple in vehicle_module():
        data.add(triple)
    for triple in descriptions:
        data.add(triple)
    extra = class_axioms(axioms) if axioms is not None else Graph()
    for triple in extra:
        data.add(triple)
    closure = set(_closure(data, engine))
    vehicles = {
        s for s, p, o in closure if p == vocab.RDF.type and o == vocab.Vehicle and isinstance(s, URIRef)
    }
    declared = {s for s in class_axioms(descriptions).subjects() if isinstance(s, URIRef)} | {
        s for s in extra.subjects() if isinstance(s, URIRef)
    }
    out = Graph()
    for s, p, o in closure:
        if p != vocab.RDF.type or s not in vehicles or not isinstance(o, URIRef):
            continue
        if not (str(o).startswith(vocab.MTRR_NS) or o in declared):
            continue
        if (s, p, o) not in descriptions:
            out.add((s, p, o))
    return out
