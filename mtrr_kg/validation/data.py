"""The data graph a validation runs on — the plan, the fleet and the ontology extract — without copying.

Copying a plan into one rdflib graph costs about 8 µs per triple (1.4 s for a 10,000-action plan, a
sixth of a 62-action start), so :class:`DataGraph` keeps the parts apart: :class:`UnionView` answers
rdflib lookups over them (the code checks and the report's explanations), and :meth:`DataGraph.store`
is the same triples in an in-memory Oxigraph store (the compiled core constraints and the SPARQL
constraints), built once per validation, each distinct rdflib term converted once.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from functools import cache
from typing import Any

import pyoxigraph as ox
from rdflib import BNode, Graph, Literal, URIRef
from rdflib.term import Node

from mtrr_kg.errors import InputError

Triple = tuple[Node, Node, Node]


class UnionView(Graph):
    """A read-only union of rdflib graphs: every lookup (``triples`` and what rdflib builds on it:
    ``value``, ``objects``, ``subjects``, ``in``, iteration) answers as one graph holding all their
    triples would, each triple once."""

    def __init__(self, graphs: Sequence[Graph]) -> None:
        super().__init__()
        self._parts = tuple(graphs)
        self._len: int | None = None

    def triples(self, triple: Any) -> Iterator[Any]:  # type: ignore[override]
        earlier: list[Graph] = []
        for part in self._parts:
            for found in part.triples(triple):
                # A triple an earlier part holds was yielded already (the fleet given twice, say).
                if earlier and any(found in e for e in earlier):
                    continue
                yield found
            earlier.append(part)

    def __len__(self) -> int:
        # pySHACL asks often (a graph's truth value is its length): counted once, the first part
        # (the plan: the large one) by its own length, each later triple checked against the earlier.
        if self._len is None:
            count = len(self._parts[0]) if self._parts else 0
            for i, part in enumerate(self._parts[1:], start=1):
                count += sum(1 for t in part if not any(t in e for e in self._parts[:i]))
            self._len = count
        return self._len

    def __bool__(self) -> bool:
        return any(len(p) for p in self._parts)

    def __iter__(self) -> Iterator[Any]:  # type: ignore[override]
        return self.triples((None, None, None))

    def add(self, triple: Any) -> Graph:  # type: ignore[override]
        raise TypeError("a validation's data graph is read-only")

    def addN(self, quads: Any) -> Graph:  # type: ignore[override]
        raise TypeError("a validation's data graph is read-only")

    def remove(self, triple: Any) -> Graph:  # type: ignore[override]
        raise TypeError("a validation's data graph is read-only")


def ox_term(term: Node) -> ox.NamedNode | ox.BlankNode | ox.Literal:
    """``term`` as an Oxigraph term; :class:`InputError` for an IRI or literal Oxigraph refuses."""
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


class _Converter:
    """rdflib → Oxigraph terms, each distinct term once, remembering the way back (the original
    rdflib term, so results name exactly the node the input holds)."""

    def __init__(self) -> None:
        self.to_ox: dict[Node, Any] = {}
        self.back: dict[Any, Node] = {}
        #: Oxigraph terms two distinct rdflib terms map to ("x" and "x"^^xsd:string).
        self.shared: set[Any] = set()

    def quads(self, graph: Graph) -> list[ox.Quad]:
        to_ox, back = self.to_ox, self.back
        out = []
        for s, p, o in graph:
            if isinstance(s, Literal) or not isinstance(p, URIRef):
                # rdflib's Turtle parser accepts a literal in the predicate position (`[ "x" "y" ]`), which
                # RDF does not: refuse the input with the offending triple (found by the plan fuzzer).
                raise InputError(
                    f"invalid triple in the RDF input: {s.n3()} {p.n3()} {o.n3()} "
                    "(a subject is an IRI or a blank node, a predicate an IRI)"
                )
            terms: list[Any] = []
            for t in (s, p, o):
                found = to_ox.get(t)
                if found is None:
                    found = to_ox[t] = ox_term(t)
                    if back.setdefault(found, t) != t:
                        self.shared.add(found)
                terms.append(found)
            out.append(ox.Quad(terms[0], terms[1], terms[2]))
        return out


@cache
def _fixed_quads(graph: Graph) -> tuple[tuple[ox.Quad, ...], tuple[tuple[Node, Any], ...]]:
    """A graph that never changes (the ontology extract), converted once for every validation."""
    conv = _Converter()
    return tuple(conv.quads(graph)), tuple(conv.to_ox.items())


class DataGraph:
    """The plan, the fleet (if any) and the ontology extract, as one data graph.

    ``fixed`` is a graph that never changes (cached: the ontology extract); ``parts`` the others, in
    order (the plan first: its lookups dominate).
    """

    def __init__(self, parts: Sequence[Graph], fixed: Graph | None = None) -> None:
        self.parts = tuple(parts)
        self.fixed = fixed
        self.graph = UnionView([*self.parts, *([fixed] if fixed is not None else [])])
        self._store: ox.Store | None = None
        self._back: dict[Any, Node] = {}
        self._shared: set[Any] = set()

    def store(self) -> ox.Store:
        """The data graph in an in-memory Oxigraph store (built on the first call).

        Raises:
            InputError: a triple or term RDF does not allow (which rdflib's parser let through).
        """
        if self._store is None:
            conv = _Converter()
            quads: list[ox.Quad] = []
            for part in self.parts:
                quads += conv.quads(part)
            if self.fixed is not None:
                fixed, terms = _fixed_quads(self.fixed)
                quads += fixed
                for rdf_term, ox_t in terms:
                    if conv.back.setdefault(ox_t, rdf_term) != rdf_term:
                        conv.shared.add(ox_t)
            store = ox.Store()
            store.bulk_extend(quads)
            self._store, self._back, self._shared = store, conv.back, conv.shared
        return self._store

    def exact(self, term: Any) -> Node | None:
        """The one rdflib term of the input that ``term`` (found in :meth:`store`) stands for, or None
        when the store changed it (a canonical literal: ``"10"`` for ``"10.0"^^xsd:decimal``) or two
        input terms share it."""
        if term in self._shared:
            return None
        return self._back.get(term)

    def term(self, term: Any) -> Node:
        """The rdflib term of the input for an Oxigraph term found in :meth:`store`."""
        found = self._back.get(term)
        return found if found is not None else rdflib_term(term)


def rdflib_term(term: Any) -> Node:
    """An Oxigraph term as an rdflib term (for terms a query made, not found in the input)."""
    if isinstance(term, ox.NamedNode):
        return URIRef(term.value)
    if isinstance(term, ox.BlankNode):
        return BNode(term.value)
    if term.language:
        return Literal(term.value, lang=term.language)
    return Literal(term.value, datatype=URIRef(term.datatype.value))


@contextmanager
def gc_paused() -> Iterator[None]:
    """Pause the cyclic garbage collector while a plan's graphs are built.

    A 10,000-action start allocates millions of long-lived rdflib objects; each allocation burst
    triggers collections that scan all of them again (about half the time of such a start). The
    objects made here are not garbage, reference counting frees the rest, and the collector runs
    again when the outermost pause ends (even on an exception).
    """
    if not gc.isenabled():
        yield  # paused by an outer caller (or by the application): leave it as it is
        return
    gc.disable()
    try:
        yield
    finally:
        gc.enable()
