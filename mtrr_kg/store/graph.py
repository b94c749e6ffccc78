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
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import parse_qs, urlsplit, urlunsplit

from mtrr_kg import redaction
from mtrr_kg.errors import ConfigError
from mtrr_kg.store.base import GraphStore

__all__ = ["SCHEMES", "open_graph_store", "parse_graph_url"]

#: Every URL scheme :func:`open_graph_store` accepts.
SCHEMES = (
    "memory",
    "oxigraph",
    "oxigraph+http",
    "oxigraph+https",
    "fuseki+http",
    "fuseki+https",
    "virtuoso+http",
    "virtuoso+https",
    "graphdb+http",
    "graphdb+https",
    "sparql+http",
    "sparql+https",
)

_HINT = (
    "use memory:, oxigraph:PATH, oxigraph+http://HOST:PORT, fuseki+http://HOST:PORT/DATASET, "
    "virtuoso+http://HOST:PORT, graphdb+http://HOST:PORT/repositories/REPO or "
    "sparql+http://HOST/QUERY?update=URL&store=URL (see docs/stores.md)"
)


class Endpoints:
    """Where a remote store answers: query, update and (optional) Graph Store Protocol URLs."""

    def __init__(
        self, flavor: str, query: str, update: str, store: str | None, timeout: float = 30.0
    ) -> None:
        self.flavor = flavor
        self.query = query
        self.update = update
        self.store = store
        self.timeout = timeout

    def __repr__(self) -> str:
        return (
            f"Endpoints({self.flavor!r}, query={self.query!r}, update={self.update!r}, "
            f"store={self.store!r}, timeout={self.timeout})"
        )


def _bad(url: str, why: str) -> ConfigError:
    return ConfigError(f"bad graph store URL {redaction.url(url)!r}: {why}", hint=_HINT)


def parse_graph_url(url: str) -> Endpoints | Path | None:
    """Check ``url``: ``None`` for ``memory:``, the folder for ``oxigraph:PATH``, else remote endpoints.

    Raises ConfigError naming the URL and what is wrong with it.
    """
    if not isinstance(url, str) or not url.strip():
        raise _bad(str(url), "it is empty")
    scheme, sep, rest = url.partition(":")
    scheme = scheme.lower()
    if not sep or scheme not in SCHEMES:
        raise _bad(url, f"unknown scheme {scheme!r}" if sep else "it has no scheme")
    if scheme == "memory":
        if rest not in ("", "//"):
            raise _bad(url, "memory: takes nothing after the colon")
        return None
    if scheme == "oxigraph":
        path = rest[2:] if rest.startswith("//") else rest
        if not path:
            raise _bad(url, "oxigraph: needs a folder, e.g. oxigraph:mtrr-data/graph")
        return Path(path).expanduser()
    return _remote(url, scheme)


def _remote(url: str, scheme: str) -> Endpoints:
    flavor, _, transport = scheme.partition("+")
    parts = urlsplit(url)
    if not parts.hostname:
        raise _bad(url, "no host")
    try:
        parts.port  # noqa: B018 - validates the port
    except ValueError:
        raise _bad(url, "the port is not a number") from None
    params = parse_qs(parts.query, keep_blank_values=True)
    unknown = set(params) - {"update", "store", "timeout"}
    if unknown:
        raise _bad(url, f"unknown parameter(s) {', '.join(sorted(unknown))}")
    timeout = 30.0
    if "timeout" in params:
        try:
            timeout = float(params["timeout"][-1])
        except ValueError:
            raise _bad(url, "timeout must be a number of seconds") from None
        if timeout <= 0:
            raise _bad(url, "timeout must be positive")
    path = parts.path.rstrip("/")
    base = urlunsplit((transport, parts.netloc, path, "", ""))
    if flavor == "oxigraph":
        return Endpoints(flavor, f"{base}/query", f"{base}/update", f"{base}/store", timeout)
    if flavor == "fuseki":
        if not path:
            raise _bad(url, "fuseki+http needs the dataset, e.g. fuseki+http://127.0.0.1:3030/ds")
        return Endpoints(flavor, f"{base}/query", f"{base}/update", f"{base}/data", timeout)
    if flavor == "virtuoso":
        return Endpoints(flavor, f"{base}/sparql", f"{base}/sparql", f"{base}/sparql-graph-crud", timeout)
    if flavor == "graphdb":
        if not path:
            raise _bad(url, "graphdb+http needs the repository, e.g. …:7200/repositories/mtrr")
        return Endpoints(flavor, base, f"{base}/statements", f"{base}/rdf-graphs/service", timeout)
    # sparql+http: the path is the query endpoint; update defaults to it, store is optional.
    update = params.get("update", [base])[-1]
    store = params.get("store", [None])[-1]
    for name, value in (("update", update), ("store", store)):
        if value is not None and urlsplit(value).scheme not in ("http", "https"):
            raise _bad(url, f"{name}= must be an http(s) URL, got {value!r}")
    return Endpoints(flavor, base, update, store or None, timeout)


def open_graph_store(url: str) -> GraphStore:
    """Open the graph store named by ``url`` (see the module docstring for the schemes).

    Raises ConfigError for a bad URL, StoreUnavailable when an embedded folder cannot be opened.
    Remote stores connect lazily: an unreachable server raises StoreUnavailable on first use.
    """
    target = parse_graph_url(url)
    if target is None:
        from mtrr_kg.store.memory import MemoryStore

        return MemoryStore()
    if isinstance(target, Path):
        from mtrr_kg.store.oxigraph import OxigraphStore

        return OxigraphStore(target, url=url)
    from mtrr_kg.store.remote import RemoteStore

    return RemoteStore(url, target)
