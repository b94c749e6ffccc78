"""Graph store URLs: how a refused one is reported, and the embedded back ends' ``memory:`` and
``oxigraph:PATH`` forms (parsed here, not in the back end, so checking a URL loads no engine).

The remote forms are parsed by :meth:`mtrr_kg.store.remote.Endpoints.from_url`.
"""

from __future__ import annotations

from pathlib import Path

from mtrr_kg import redaction
from mtrr_kg.errors import ConfigError

__all__ = ["URL_HINT", "bad_graph_url", "embedded_path"]

#: How to write a graph store URL (the hint of every refused one).
URL_HINT = (
    "use memory:, oxigraph:PATH, oxigraph+http://HOST:PORT, fuseki+http://HOST:PORT/DATASET, "
    "virtuoso+http://HOST:PORT, graphdb+http://HOST:PORT/repositories/REPO or "
    "sparql+http://HOST/QUERY?update=URL&store=URL (see docs/stores.md)"
)


def bad_graph_url(url: str, why: str) -> ConfigError:
    """The error for a graph store URL that cannot be used: the URL (password masked) and ``why``."""
    return ConfigError(f"bad graph store URL {redaction.url(url)!r}: {why}", hint=URL_HINT)


def embedded_path(url: str) -> Path | None:
    """The folder of an ``oxigraph:PATH`` URL, None for ``memory:``; ConfigError for what is wrong."""
    scheme, _, rest = url.partition(":")
    if scheme.lower() == "memory":
        if rest not in ("", "//"):
            raise bad_graph_url(url, "memory: takes nothing after the colon")
        return None
    path = rest[2:] if rest.startswith("//") else rest
    if not path:
        raise bad_graph_url(url, "oxigraph: needs a folder, e.g. oxigraph:mtrr-data/graph")
    return Path(path).expanduser()
