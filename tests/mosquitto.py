"""The private Mosquitto broker of :mod:`mtrr_kg.testing.mosquitto`, and the ``mosquitto`` fixture.

Tests use the :func:`mosquitto` fixture, which calls :func:`tests.conftest.unavailable` when the
``mosquitto`` binary is missing (skip locally, fail in CI).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from mtrr_kg.config import BrokerSettings
from mtrr_kg.testing.mosquitto import (
    Broker,
    TlsFiles,
    make_tls_files,
    mosquitto_binary,
    password_file,
    running_mosquitto,
)
from mtrr_kg.transport.mqtt import MqttTransport
from tests.conftest import unavailable

__all__ = [
    "Broker",
    "TlsFiles",
    "client_factory",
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


@pytest.fixture
def client_factory(mosquitto: Broker) -> Iterator[Callable[..., MqttTransport]]:
    """``make(client_id, connect=True, **MqttTransport options)``: transports on the private broker,
    each closed at the end of the test."""
    made: list[MqttTransport] = []

    def make(client_id: str, *, connect: bool = True, **kwargs: object) -> MqttTransport:
        t = MqttTransport(BrokerSettings(url=mosquitto.url), client_id=client_id, **kwargs)  # type: ignore[arg-type]
        if connect:
            t.connect(timeout=5)
        made.append(t)
        return t

    yield make
    for t in made:
        t.close()
