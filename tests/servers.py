"""Real graph servers for tests: the session fixtures ``oxigraph_server`` and ``virtuoso_server``
over :mod:`mtrr_kg.testing.servers`, each started once per session and stopped at the end.

Import them into a test module or a conftest: ``from tests.servers import oxigraph_server,
virtuoso_server``; each yields a :class:`~mtrr_kg.testing.servers.Server` whose ``url`` is an
``open_graph_store`` URL. A missing binary calls :func:`tests.conftest.unavailable` (skip locally,
fail in CI); a server that does not come up fails the test with the tail of its log.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager, ExitStack, contextmanager

import pytest

from mtrr_kg.testing.servers import (
    Server,
    ServerError,
    find_oxigraph,
    start_oxigraph,
    start_virtuoso,
    virtuoso_binaries,
)
from tests.conftest import unavailable

__all__ = [
    "Server",
    "ServerError",
    "find_oxigraph",
    "oxigraph_server",
    "start_oxigraph",
    "start_virtuoso",
    "virtuoso_binaries",
    "virtuoso_server",
]


# One server of each kind per test session, however many test modules import the fixtures: pytest
# makes one session fixture per importing module, so they share the process through this registry
# (reference-counted; the last teardown, at the end of the session, stops it).
_RUNNING: dict[str, tuple[Server, ExitStack, list[int]]] = {}


@contextmanager
def _shared(kind: str, start: Callable[[], AbstractContextManager[Server]]) -> Iterator[Server]:
    if kind not in _RUNNING:
        stack = ExitStack()
        server = stack.enter_context(start())
        _RUNNING[kind] = (server, stack, [0])
    server, stack, users = _RUNNING[kind]
    users[0] += 1
    try:
        yield server
    finally:
        users[0] -= 1
        if users[0] == 0:
            del _RUNNING[kind]
            stack.close()


@pytest.fixture(scope="session")
def oxigraph_server() -> Iterator[Server]:
    """A real ``oxigraph serve`` for the whole session (unavailable() when the binary is missing)."""
    binary = find_oxigraph()
    if binary is None:
        unavailable("the oxigraph server binary is not installed (pip install oxigraph)")
    try:
        with _shared("oxigraph", lambda: start_oxigraph(binary)) as server:
            yield server
    except ServerError as exc:
        pytest.fail(str(exc))


@pytest.fixture(scope="session")
def virtuoso_server() -> Iterator[Server]:
    """A real Virtuoso for the whole session (unavailable() when virtuoso-t/isql-vt are missing)."""
    binaries = virtuoso_binaries()
    if binaries is None:
        unavailable("Virtuoso is not installed (Debian: apt-get install virtuoso-opensource)")
    try:
        with _shared("virtuoso", lambda: start_virtuoso(*binaries)) as server:
            yield server
    except ServerError as exc:
        pytest.fail(str(exc))
