"""The in-memory graph store (``memory:``): pyoxigraph without a folder, for tests and one-shot runs.

Same engine and behaviour as :class:`mtrr_kg.store.oxigraph.OxigraphStore`; everything is lost when
the process ends.
"""

from __future__ import annotations

from mtrr_kg.store.oxigraph import OxigraphStore

__all__ = ["MemoryStore"]


class MemoryStore(OxigraphStore):
    """A pyoxigraph in-memory store; ``flush`` is a no-op and ``close`` drops the data."""

    def __init__(self) -> None:
        super().__init__(None, url="memory:")
