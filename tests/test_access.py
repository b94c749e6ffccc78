"""Spoofing and access: a report on ``mtrr/vehicles/A/…`` claiming vehicle B is refused (unit, and
over the broker); broker user name/password and TLS work for ``mtrr serve`` and the simulator against
a Mosquitto with a password file; a wrong password is refused with a clear error."""

from __future__ import annotations

import json
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mtrr_kg import protocol
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import MessageError, TransportError
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import Notification
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, state_vector, wait_until
from mtrr_kg.transport import InProcessBus
from mtrr_kg.transport.mqtt import MqttTransport
from tests.conftest import EXAMPLES, unavailable
from tests.mosquitto import (
    Broker,
    TlsFiles,
    make_tls_files,
    mosquitto_binary,
    password_file,
    running_mosquitto,
)
from tests.reliability import ServeProcess, SimThread, history_ids

USER, SECRET = "mtrr", "s3cret-pass"


def spoofed(claimed: str, msg_id: str = "spoof-1") -> dict[str, object]:
    return state_vector(claimed, time="2026-12-12T10:00:00Z", msg_id=msg_id)


def test_a_report_claiming_another_vehicle_is_refused(tmp_path: Path) -> None:
    with pytest.raises(MessageError, match="PORTO1"):
        protocol.parse_state_vector(protocol.state_topic("NTNU"), json.dumps(spoofed("PORTO1")).encode())
    graph = open_graph_store("memory:")
    with History(f"sqlite:///{tmp_path / 'h.sqlite'}") as history:
        bus = InProcessBus()
        manager = MissionManager(graph, history, bus, clock=FakeClock())
        manager.load_fleet(read_rdf(EXAMPLES / "fleet.ttl"))  # NTNU is registered: only spoofing is refused
        notes: list[Notification] = []
        manager.observe(notes.append)
        manager.attach()
        for topic in (
            protocol.state_topic("NTNU"),
            protocol.status_topic("NTNU"),
            protocol.events_topic("NTNU"),
        ):
            bus.publish(topic, spoofed("PORTO1"), qos=1)
        bus.pump()
        manager.flush_intake()
        assert (
            history.count("state_vectors") == history.count("status_reports") == history.count("events") == 0
        )
        assert [n.kind for n in notes if n.kind != "fleet_loaded"] == ["message_refused"] * 3
        assert all(n.vehicle == "NTNU" for n in notes if n.kind == "message_refused")


@pytest.fixture
def secured(tmp_path: Path) -> Iterator[tuple[Broker, TlsFiles]]:
    if mosquitto_binary() is None:
        unavailable("mosquitto is not installed")
    tls = make_tls_files(tmp_path / "tls")
    passwd = password_file(tmp_path, {USER: SECRET})
    with running_mosquitto(tmp_path, password_file=passwd, tls=tls) as broker:
        yield broker, tls


@pytest.mark.real
def test_wrong_password_or_no_credentials_are_refused_with_a_clear_error(
    secured: tuple[Broker, TlsFiles], tmp_path: Path
) -> None:
    broker, tls = secured
    for user, secret in ((USER, "wrong"), (None, None)):
        t = MqttTransport(
            BrokerSettings(broker.url, user, secret, str(tls.ca)), client_id="bad", clean_start=True
        )
        with pytest.raises(TransportError, match="refused the connection") as info:
            t.connect(timeout=10)
        if user is not None:
            assert "MTRR_BROKER_PASSWORD" in str(info.value.hint)
    # Without the CA, the server certificate is not trusted: a TLS error, not a silent plain connection.
    t = MqttTransport(BrokerSettings(broker.url, USER, SECRET, None), client_id="noca", clean_start=True)
    with pytest.raises(TransportError):
        t.connect(timeout=10)
    serve = ServeProcess(
        broker.url,
        tmp_path,
        extra=("--username", USER),
        env={"MTRR_BROKER_PASSWORD": "wrong", "MTRR_BROKER_CA": str(tls.ca)},
    )
    with pytest.raises(RuntimeError, match="refused the connection"):
        serve.start(timeout=60)


@pytest.mark.real
def test_serve_and_sim_work_with_credentials_over_tls_and_spoofing_is_refused(
    secured: tuple[Broker, TlsFiles], tmp_path: Path
) -> None:
    broker, tls = secured
    settings = BrokerSettings(broker.url, USER, SECRET, str(tls.ca))
    serve = ServeProcess(
        broker.url,
        tmp_path,
        # The simulated fleet is not registered here (no fleet loaded): its vehicles announce themselves.
        extra=("--username", USER, "--accept-unregistered"),
        env={"MTRR_BROKER_PASSWORD": SECRET, "MTRR_BROKER_CA": str(tls.ca)},
    )
    serve.start()
    sqlite = tmp_path / "data" / "history.sqlite"
    try:
        sim = SimThread(broker.url, rate_hz=1.0, speedup=10.0, settings=settings).start()
        try:
            wait_until(lambda: history_ids(sqlite, "state_vectors")[0] >= 20, 30, "vectors over TLS")
        finally:
            sim.stop()
        notes: list[dict[str, object]] = []
        got = threading.Event()
        with MqttTransport(settings, client_id="spoofer", clean_start=True) as t:

            def on_note(topic: str, payload: bytes) -> None:
                note = json.loads(payload)
                if note["kind"] == "message_refused":
                    notes.append(note)
                    got.set()

            t.subscribe(protocol.NOTIFICATIONS, on_note)
            t.publish(protocol.state_topic("NTNU"), json.dumps(spoofed("PORTO1", "spoof-x")).encode(), qos=1)
            assert got.wait(20), "no refusal notified"
            time.sleep(0.3)
        assert "PORTO1" in str(notes[0]["detail"]) and notes[0]["vehicle"] == "NTNU"
        assert ("PORTO1", "spoof-x") not in history_ids(sqlite, "state_vectors")[1]
        assert ("NTNU", "spoof-x") not in history_ids(sqlite, "state_vectors")[1]
    finally:
        serve.stop()
