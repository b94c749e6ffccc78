"""Shared fixtures. Real-server tests call :func:`unavailable` when their server is missing: it skips
locally, and fails when ``MTRR_REQUIRE_REAL=1`` (set by ``.ci/run``), so CI cannot pass by skipping."""

from __future__ import annotations

import os
import socket
from pathlib import Path
from typing import NoReturn

import pytest

REPO = Path(__file__).resolve().parent.parent
EXAMPLES = REPO / "examples"
DATA = Path(__file__).resolve().parent / "data"

# Every `mtrr serve` a test starts listens for HTTP on a free port, never on the shared default 8080.
os.environ.setdefault("MTRR_HTTP", "127.0.0.1:0")


def unavailable(reason: str) -> NoReturn:
    """Skip (locally) or fail (in CI) a test whose real server is not there."""
    if os.environ.get("MTRR_REQUIRE_REAL") == "1":
        pytest.fail(f"real-server test cannot run in CI: {reason}")
    pytest.skip(reason)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@pytest.fixture
def examples() -> Path:
    return EXAMPLES


#: Fixtures that start or reach a real server (Mosquitto, Oxigraph, Virtuoso, PostgreSQL, MariaDB).
SERVER_FIXTURES = frozenset(
    {"mosquitto", "oxigraph_server", "virtuoso_server", "postgres_with_password", "mariadb_url"}
)
#: Parameters of the history fixture ``db_url`` (tests/test_history.py) that are database servers.
SERVER_DATABASES = frozenset({"postgresql", "mysql"})


def needs_a_server(item: pytest.Item) -> bool:
    """Whether a collected test uses a server fixture, or a server back end of ``db_url``."""
    names = set(getattr(item, "fixturenames", ()))
    callspec = getattr(item, "callspec", None)
    database = callspec.params.get("db_url") if callspec is not None else None
    return bool(names & SERVER_FIXTURES) or database in SERVER_DATABASES


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Mark ``real`` every test that needs a server, whether or not its module says so, so that
    ``make check`` (``-m "not real and not slow"``) never starts or waits for one."""
    for item in items:
        if needs_a_server(item) and item.get_closest_marker("real") is None:
            item.add_marker(pytest.mark.real)
