"""The private Mosquitto broker of :mod:`mtrr_kg.testing.mosquitto`, and the ``mosquitto`` fixture.

Tests use the :func:`mosquitto` fixture, which calls :func:`tests.conftest.unavailable` when the
``mosquitto`` binary is missing (skip locally, fail in CI).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

from mtrr_kg.testing.mosquitto import (
    Broker,
    TlsFiles,
    make_tls_files,
    mosquitto_binary,
    password_file,
    running_mosquitto,
)
from tests.conftest import unavailable

__all__ = [
    "Broker",
    "TlsFiles",
    "make_tls_files",
    "mosquitto",
    "mosquitto_binary",
    "password_file",
    "running_mosquitto",
]


@pytest.fixture
def mosquitto(tmp_path: Path) -> Iterator[Broker]:
    """A private anonymous broker (skips locally / fails in CI when mosquitto is missing)."""
    if mosquitto_binary() is None:
        unavailable("mosquitto is not installed")
    with running_mosquitto(tmp_path) as broker:
        yield broker
