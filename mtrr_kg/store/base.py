"""The graph store interface: the one point where the core meets a triple store.

Small on purpose (like httpx's transport cut): bulk-add quads to a named graph, SELECT/ASK/CONSTRUCT
with bound parameters, UPDATE, clear, export. Terms at this interface are rdflib terms; bulk writes may
also be handed over as N-Quads text (``load``), which every back end ingests without per-term work.

Parameters are *bound*, never formatted into query text: each back end uses the engine's own
mechanism (pyoxigraph ``substitutions``, rdflib ``initBindings``) or, for remote endpoints, a VALUES
block built from terms serialized and checked by the library.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Mapping
from typing import ClassVar, Self

from rdflib import Graph, Literal, URIRef
from rdflib.term import BNode, Node

from mtrr_kg.store.urls import bad_graph_url

Term = URIRef | Literal | BNode
Quad = tuple[Node, Node, Node, URIRef]  # subject, predicate, object, named graph
Bindings = Mapping[str, Node]
Row = dict[str, Node]


class GraphStore(ABC):
    """A triple store holding the fleet graph and one named graph per mission.

    Every method raises :class:`mtrr_kg.errors.StoreUnavailable` when the store cannot be reached, and
    :class:`mtrr_kg.errors.QueryError` for a malformed or refused query. A write either applies whole
    or not at all.
    """

    #: True when writes are durable on return (fsync'd); embedded RocksDB is not, so the history
    #: database stays the journal of record and the writer replays past its watermark on start-up.
    durable_writes: ClassVar[bool] = False
    #: True when the store lives in this process (no network round trip per call).
    embedded: ClassVar[bool] = False

    url: str

    @classmethod
    def from_url(cls, url: str) -> Self:
        """Open the store ``url`` names (a URL of this back end's scheme; see
        :func:`mtrr_kg.store.graph.open_graph_store`); ConfigError for a URL it cannot use."""
        raise bad_graph_url(url, f"{cls.__name__} is not opened by URL")

    @abstractmethod
    def add(self, quads: Iterable[Quad]) -> int:
        """Add quads in one transaction; returns how many were given."""

    @abstractmethod
    def load(self, data: str | bytes, format: str = "nquads", graph: URIRef | None = None) -> None:
        """Bulk-load RDF text (``nquads``, ``ntriples``, ``turtle``), into ``graph`` for triple formats."""

    def bulk_load(self, nquads: str) -> None:
        """Store N-Quads text as fast as the back end can, *possibly not atomically*: a failure may
        leave part of it stored. Only for idempotent batches that are written again until they are
        known to be in (the graph writer's replays past its watermark). By default :meth:`load`
        (atomic); a back end with a faster non-transactional loader overrides it.

        Raises RdfSyntaxError for text that does not parse, StoreError when the write fails."""
        self.load(nquads, "nquads")

    @abstractmethod
    def select(self, query: str, bindings: Bindings | None = None) -> list[Row]:
        """Run a SELECT; rows map variable names to rdflib terms (unbound variables are absent)."""

    @abstractmethod
    def ask(self, query: str, bindings: Bindings | None = None) -> bool:
        """Run an ASK."""

    @abstractmethod
    def construct(self, query: str, bindings: Bindings | None = None) -> Graph:
        """Run a CONSTRUCT or DESCRIBE; returns an rdflib graph."""

    @abstractmethod
    def update(self, update: str, bindings: Bindings | None = None) -> None:
        """Run a SPARQL 1.1 Update (atomic)."""

    @abstractmethod
    def clear(self, graph: URIRef | None = None) -> None:
        """Remove one named graph, or everything when ``graph`` is None."""

    @abstractmethod
    def export(self, format: str = "nquads", graph: URIRef | None = None) -> bytes:
        """Serialize one graph (triple formats) or the whole store (``nquads``, ``trig``)."""

    @abstractmethod
    def count(self, graph: URIRef | None = None) -> int:
        """Number of quads in ``graph``, or in the whole store."""

    def flush(self) -> None:  # noqa: B027 - optional hook, a no-op where writes are already durable
        """Push buffered writes to disk, where the engine buffers them."""

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release files and connections; the store is unusable afterwards."""

    def __enter__(self) -> GraphStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
