"""Checks that a store exists before a reading command opens it.

Opening an embedded graph (``oxigraph:PATH``) or a SQLite history creates it when it is missing, which
is right for ``mtrr serve`` and ``mtrr kg load`` but wrong for a command that only reads: a typo in
``--data`` would create an empty store and answer "0 quads". Reading commands call these first; a
store that is not there is a :class:`~mtrr_kg.errors.MissingStore` naming its path (exit 2), and
nothing is created. Remote stores and server databases are not checked here: they are not created by
opening them, and an unreachable one is reported when first used.
"""

from __future__ import annotations

from pathlib import Path

from sqlalchemy.engine import make_url
from sqlalchemy.exc import ArgumentError

from mtrr_kg.errors import MissingStore
from mtrr_kg.store.graph import parse_graph_url

#: The file RocksDB keeps in every database folder (what tells an Oxigraph store from any folder).
_ROCKSDB_MARKER = "CURRENT"

_HINT = "give the data folder with --data (mtrr demo leaves its stores in mtrr-demo), or the store's URL"


def require_graph_store(url: str) -> None:
    """Raise MissingStore when ``url`` is an embedded graph (``oxigraph:PATH``) that does not exist.

    A bad URL is left to :func:`~mtrr_kg.store.graph.open_graph_store` to explain (ConfigError).
    """
    target = parse_graph_url(url)
    if isinstance(target, Path) and not (target / _ROCKSDB_MARKER).is_file():
        what = "is not a graph store" if target.exists() else "does not exist"
        raise MissingStore(f"no graph store at {target}: the folder {what} (nothing was created)", hint=_HINT)


def require_history(url: str) -> None:
    """Raise MissingStore when ``url`` is a SQLite history file that does not exist."""
    try:
        parsed = make_url(url)
    except ArgumentError:
        return  # History() explains a bad URL
    if parsed.get_backend_name() != "sqlite":
        return
    database = parsed.database
    if not database or database == ":memory:" or database.startswith("file:"):
        return
    if not Path(database).is_file():
        raise MissingStore(
            f"no history at {database}: the file does not exist (nothing was created)", hint=_HINT
        )
