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
