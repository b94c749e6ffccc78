"""The in-memory graph store (``memory:``): pyoxigraph without a folder, for tests and one-shot runs.

Same engine and behaviour as :class:`mtrr_kg.store.oxigraph.OxigraphStore`; everything is lost when
the process ends.
"""

from __future__ import annotations

from typing import Self

from mtrr_kg.errors import ConfigError
from mtrr_kg.store.oxigraph import OxigraphStore
from mtrr_kg.store.urls import embedded_path

__all__ = ["MemoryStore"]


class MemoryStore(OxigraphStore):
    """A pyoxigraph in-memory store; ``flush`` is a no-op and ``close`` drops the data."""

    def __init__(self) -> None:
        super().__init__(None, url="memory:")

    @classmethod
    def from_url(cls, url: str) -> Self:
        """``memory:``; ConfigError for anything after the colon."""
        if embedded_path(url) is not None:
            raise ConfigError(f"{url!r} names a store folder; open it with OxigraphStore")
        return cls()
