"""Graph back ends chosen by URL: :func:`open_graph_store` (documented in docs/stores.md).

=================================================  ==========================================
URL                                                back end
=================================================  ==========================================
``memory:``                                        pyoxigraph in memory
``oxigraph:PATH``                                  pyoxigraph on disk, folder PATH (the default)
``oxigraph+http://HOST:PORT``                      Oxigraph server (``/query``, ``/update``, ``/store``)
``fuseki+http://HOST:PORT/DATASET``                Apache Jena Fuseki (``/DATASET/query`` …``/data``)
``virtuoso+http://HOST:PORT``                      Virtuoso (``/sparql``, ``/sparql-graph-crud``)
``graphdb+http://HOST:PORT/repositories/REPO``     GraphDB (``…/statements``, ``…/rdf-graphs/service``)
``sparql+http://HOST/QUERY?update=URL&store=URL``  any SPARQL 1.1 endpoint, URLs given
=================================================  ==========================================

``https`` works wherever ``http`` does (``oxigraph+https://…``). Remote URLs may also carry
``timeout=SECONDS`` in their query string.

This module is only the table from scheme to implementation: each back end parses its own URLs
(``from_url``; the server flavours and their paths live in :mod:`mtrr_kg.store.remote`), and is
imported when a URL names it, never before (so the CLI does not load httpx to open an embedded store,
and no back end imports this module back).
"""

from __future__ import annotations

import importlib
from pathlib import Path
from typing import TYPE_CHECKING

from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.urls import bad_graph_url, embedded_path

if TYPE_CHECKING:
    from mtrr_kg.store.remote import Endpoints

__all__ = ["SCHEMES", "implementation", "open_graph_store", "parse_graph_url"]

_REMOTE = ("mtrr_kg.store.remote", "RemoteStore")
#: URL scheme → (module, class) of the back end that serves it; imported on first use.
_IMPLEMENTATIONS: dict[str, tuple[str, str]] = {
    "memory": ("mtrr_kg.store.memory", "MemoryStore"),
    "oxigraph": ("mtrr_kg.store.oxigraph", "OxigraphStore"),
    **{
        f"{flavor}+{transport}": _REMOTE
        for flavor in ("oxigraph", "fuseki", "virtuoso", "graphdb", "sparql")
        for transport in ("http", "https")
    },
}

#: Every URL scheme :func:`open_graph_store` accepts.
SCHEMES = tuple(_IMPLEMENTATIONS)


def _scheme(url: str) -> str:
    """The (lower-cased) scheme of a graph store URL; ConfigError when it has none we know."""
    if not isinstance(url, str) or not url.strip():
        raise bad_graph_url(str(url), "it is empty")
    scheme, sep, _ = url.partition(":")
    scheme = scheme.lower()
    if not sep or scheme not in _IMPLEMENTATIONS:
        raise bad_graph_url(url, f"unknown scheme {scheme!r}" if sep else "it has no scheme")
    return scheme


def implementation(url: str) -> type[GraphStore]:
    """The back-end class serving ``url``'s scheme (imported now); ConfigError for an unknown scheme."""
    module, name = _IMPLEMENTATIONS[_scheme(url)]
    cls: type[GraphStore] = getattr(importlib.import_module(module), name)
    return cls


def parse_graph_url(url: str) -> Endpoints | Path | None:
    """Check ``url``: ``None`` for ``memory:``, the folder for ``oxigraph:PATH``, else remote endpoints.

    Raises ConfigError naming the URL and what is wrong with it.
    """
    if _scheme(url) in ("memory", "oxigraph"):
        return embedded_path(url)
    from mtrr_kg.store.remote import Endpoints

    return Endpoints.from_url(url)


def open_graph_store(url: str) -> GraphStore:
    """Open the graph store named by ``url`` (see the module docstring for the schemes).

    Raises ConfigError for a bad URL, StoreUnavailable when an embedded folder cannot be opened.
    Remote stores connect lazily: an unreachable server raises StoreUnavailable on first use.
    """
    return implementation(url).from_url(url)
