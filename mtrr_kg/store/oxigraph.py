"""The embedded graph store: pyoxigraph on disk (a RocksDB folder), the default back end.

No server, no network: every call is an in-process function call. Queries and updates receive bound
parameters from the binder of :mod:`mtrr_kg.store.binding` — the same mechanism as the remote back
ends, so a query means the same on every store. (pyoxigraph 0.5 ``substitutions`` were tried first:
they refuse any variable that is not in the SELECT projection, e.g. a bound ``?vehicle`` or ``?g``,
and updates cannot take them at all.)

Durability: RocksDB writes are atomic (each ``add``/``load``/``update`` applies whole or not at
all) but not fsync'd on return; :meth:`OxigraphStore.flush` forces them to disk. A crash can lose the
last writes, never half of one, which is why the history database is the journal of record.
Only one process may open a folder at a time (RocksDB holds a lock on it).
"""

from __future__ import annotations

import gc
import os
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, ClassVar, Self

import pyoxigraph as ox
from rdflib import Graph, URIRef

from mtrr_kg.errors import ConfigError, QueryError, RdfSyntaxError, StoreError, StoreUnavailable
from mtrr_kg.store.base import Bindings, GraphStore, Quad, Row
from mtrr_kg.store.binding import bind
from mtrr_kg.store.forms import query_form, syntax_error
from mtrr_kg.store.terms import EXPORT_PREFIXES, from_ox, rdf_format, to_ox_graph, to_ox_quad
from mtrr_kg.store.urls import embedded_path

__all__ = ["OxigraphStore", "bind"]

#: ``add`` switches from one transaction (``extend``) to the bulk loader above this many quads.
BULK_THRESHOLD = 200_000

_COUNT_BY_GRAPH = "SELECT ?g (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } } GROUP BY ?g"
_COUNT_GRAPH = "SELECT (COUNT(*) AS ?n) WHERE { GRAPH ?g { ?s ?p ?o } }"  # ?g bound by VALUES


_RESULTS = {"SELECT": ox.QuerySolutions, "ASK": ox.QueryBoolean, "CONSTRUCT": ox.QueryTriples}


def _wrong_form(query: str, expected: tuple[str, ...], engine_error: str | None = None) -> QueryError | None:
    """The error for a text of another form than ``expected`` (None when it is of that form); for a
    text that parses as nothing, it carries the engine's message when there is one."""
    form = query_form(query)
    if form in expected:
        return None
    got = "an update" if form == "UPDATE" else form
    error = syntax_error(query)
    if error is not None and engine_error:
        error = engine_error
    return QueryError(
        f"expected a {' or '.join(expected)} query, got {got}"
        + (f" (or a text that does not parse: {error})" if error else "")
    )


class OxigraphStore(GraphStore):
    """pyoxigraph ``Store`` behind the :class:`GraphStore` interface.

    ``path`` is the store folder (created if missing); ``None`` gives an in-memory store (see
    :class:`mtrr_kg.store.memory.MemoryStore`). Raises StoreUnavailable when the folder cannot be
    opened (locked by another process, unreadable).
    """

    durable_writes: ClassVar[bool] = False
    embedded: ClassVar[bool] = True
    #: xsd:double literals read back with their datatype and lexical form.
    keeps_double_datatype: bool = True

    def __init__(self, path: str | os.PathLike[str] | None, url: str | None = None) -> None:
        self.path = None if path is None else Path(path)
        self.url = url or ("memory:" if path is None else f"oxigraph:{path}")
        try:
            if self.path is not None:
                self.path.mkdir(parents=True, exist_ok=True)
            self._store: ox.Store | None = ox.Store(None if path is None else str(path))
        except OSError as exc:
            locked = "lock" in str(exc).lower()
            raise StoreUnavailable(
                f"cannot open the graph store folder {path}: {exc}",
                hint="another process holds it open; stop it, or share the store through a server"
                if locked
                else "check that the folder is writable",
            ) from exc

    @classmethod
    def from_url(cls, url: str) -> Self:
        """``oxigraph:PATH`` (the folder, created if missing); ConfigError for another URL."""
        path = embedded_path(url)
        if path is None:
            raise ConfigError(f"{url!r} names an in-memory store; open it with MemoryStore")
        return cls(path, url=url)

    # --- plumbing
    @property
    def store(self) -> ox.Store:
        """The underlying pyoxigraph store; StoreError once closed."""
        if self._store is None:
            raise StoreError(f"the graph store {self.url} is closed")
        return self._store

    def _query(self, query: str, bindings: Bindings | None, expected: tuple[str, ...]) -> Any:
        # No parse of our own on this path: pyoxigraph's query parser refuses an update (or an update
        # smuggled after a query), and the kind of result it returns tells the form. Only a refusal
        # asks the (slower) form parser, to say what the text was.
        try:
            result = self.store.query(bind(query, bindings))
        except (SyntaxError, RuntimeError) as exc:
            raise _wrong_form(query, expected, str(exc)) or QueryError(f"SPARQL syntax error: {exc}") from exc
        except OSError as exc:
            raise StoreError(f"query failed on {self.url}: {exc}") from exc
        if not isinstance(result, _RESULTS[expected[0]]):
            raise _wrong_form(query, expected) or QueryError(f"expected a {' or '.join(expected)} query")
        return result

    # --- writes
    def add(self, quads: Iterable[Quad]) -> int:
        """Add quads atomically (one transaction); above BULK_THRESHOLD quads the bulk loader is used,
        which is faster but not atomic if the disk fails midway."""
        try:
            converted = [to_ox_quad(s, p, o, g) for s, p, o, g in quads]
        except (TypeError, ValueError) as exc:
            raise QueryError(f"invalid quad: {exc}") from exc
        try:
            if len(converted) > BULK_THRESHOLD:
                self.store.bulk_extend(converted)
            else:
                self.store.extend(converted)
        except OSError as exc:
            raise StoreError(f"write failed on {self.url}: {exc}") from exc
        return len(converted)

    def load(self, data: str | bytes, format: str = "nquads", graph: URIRef | None = None) -> None:
        """Parse and store RDF text in one transaction, with no per-term Python work.

        Raises RdfSyntaxError for text that does not parse (nothing is stored then)."""
        info = rdf_format(format)
        try:
            self.store.load(data, info.ox_format, to_graph=None if graph is None else to_ox_graph(graph))
        except SyntaxError as exc:
            raise RdfSyntaxError(f"{info.name} data does not parse: {exc}") from exc
        except OSError as exc:
            raise StoreError(f"load failed on {self.url}: {exc}") from exc

    def bulk_load(self, nquads: str) -> None:
        """The engine's bulk loader: about 3x faster than :meth:`load` on large batches but not
        transactional (a crash midway leaves part of the text stored; see the base class)."""
        try:
            self.store.bulk_load(nquads, ox.RdfFormat.N_QUADS)
        except SyntaxError as exc:
            raise RdfSyntaxError(f"N-Quads for a bulk load on {self.url} do not parse: {exc}") from exc
        except OSError as exc:
            raise StoreError(f"bulk load failed on {self.url}: {exc}") from exc

    def update(self, update: str, bindings: Bindings | None = None) -> None:
        text = bind(update, bindings)
        try:
            self.store.update(text)
        except (SyntaxError, RuntimeError) as exc:
            raise QueryError(f"SPARQL update syntax error: {exc}") from exc
        except OSError as exc:
            raise StoreError(f"update failed on {self.url}: {exc}") from exc

    def clear(self, graph: URIRef | None = None) -> None:
        try:
            if graph is None:
                self.store.clear()
            else:
                self.store.remove_graph(to_ox_graph(graph))
        except OSError as exc:
            raise StoreError(f"clear failed on {self.url}: {exc}") from exc

    # --- reads
    def select(self, query: str, bindings: Bindings | None = None) -> list[Row]:
        solutions = self._query(query, bindings, ("SELECT",))
        names = [v.value for v in solutions.variables]
        rows: list[Row] = []
        # Oxigraph evaluates lazily: a failure (a SERVICE endpoint that does not answer, a type
        # error) surfaces while iterating, so the mapping to our errors must cover the loop too.
        with self._evaluation():
            for solution in solutions:
                row: Row = {}
                for index, name in enumerate(names):
                    value = solution[index]
                    if value is not None:
                        row[name] = from_ox(value)
                rows.append(row)
        return rows

    def ask(self, query: str, bindings: Bindings | None = None) -> bool:
        return bool(self._query(query, bindings, ("ASK",)))

    def construct(self, query: str, bindings: Bindings | None = None) -> Graph:
        triples = self._query(query, bindings, ("CONSTRUCT", "DESCRIBE"))
        graph = Graph()
        with self._evaluation():
            for triple in triples:
                graph.add((from_ox(triple.subject), from_ox(triple.predicate), from_ox(triple.object)))
        return graph

    @contextmanager
    def _evaluation(self) -> Iterator[None]:
        """Map errors raised while a lazy result is read to QueryError / StoreError."""
        try:
            yield
        except (SyntaxError, RuntimeError) as exc:
            raise QueryError(f"query failed: {exc}") from exc
        except OSError as exc:
            raise StoreError(f"query failed on {self.url}: {exc}") from exc

    def export(self, format: str = "nquads", graph: URIRef | None = None) -> bytes:
        info = rdf_format(format)
        if graph is None and not info.datasets:
            raise ConfigError(f"{info.name} holds one graph: name the graph to export, or use nquads/trig")
        try:
            prefixes = EXPORT_PREFIXES if info.ox_format in (ox.RdfFormat.TURTLE, ox.RdfFormat.TRIG) else None
            if graph is None:
                data = self.store.dump(format=info.ox_format, prefixes=prefixes)
            else:
                data = self.store.dump(
                    format=info.ox_format, from_graph=to_ox_graph(graph), prefixes=prefixes
                )
        except OSError as exc:
            raise StoreError(f"export failed on {self.url}: {exc}") from exc
        return data or b""

    def count(self, graph: URIRef | None = None) -> int:
        try:
            if graph is None:
                return len(self.store)
            result = self.store.query(bind(_COUNT_GRAPH, {"g": graph}))
            assert isinstance(result, ox.QuerySolutions)
            solution = next(iter(result))
            count = solution[0]
            assert isinstance(count, ox.Literal)
            return int(count.value)
        except OSError as exc:
            raise StoreError(f"count failed on {self.url}: {exc}") from exc

    def graph_sizes(self) -> dict[URIRef, int]:
        """Quads per named graph (an optional method of the back ends, used by ``mtrr kg stats``)."""
        sizes: dict[URIRef, int] = {}
        for row in self.select(_COUNT_BY_GRAPH):
            graph = row.get("g")
            if isinstance(graph, URIRef):
                sizes[graph] = int(str(row["n"]))
        return sizes

    def flush(self) -> None:
        """Force buffered RocksDB writes to disk (a no-op in memory)."""
        if self.path is None:
            return
        try:
            self.store.flush()
        except OSError as exc:
            raise StoreError(f"flush failed on {self.url}: {exc}") from exc

    def close(self) -> None:
        """Release the folder (and its lock); the store is unusable afterwards."""
        if self._store is None:
            return
        on_disk = self.path is not None
        if on_disk:
            self.flush()
        self._store = None
        if on_disk:
            # The folder's lock goes with the last reference to the engine, and a query's answer holds
            # one. A caller's frame with such an answer in it can outlive the call in a reference cycle
            # (a parse error caught below it, in rdflib's parser, keeps its traceback's frames): so an
            # in-process reopen found the folder locked. Collect the cycles now, once per close.
            gc.collect()
