"""`mtrr serve` intake over a real Mosquitto: what ``--state-qos 1`` promises (issue 14, item 1), and
that a store error on one message never ends the process (item 2)."""

from __future__ import annotations

import json
import os
import time
import uuid
from collections.abc import Iterator
from pathlib import Path

import paho.mqtt.client as paho
import pytest
import sqlalchemy as sa
from paho.mqtt.enums import CallbackAPIVersion, MQTTProtocolVersion

from mtrr_kg.store.history import History
from mtrr_kg.testing import state_vector
from tests.conftest import EXAMPLES, unavailable
from tests.mosquitto import Broker, mosquitto  # noqa: F401  (fixture)
from tests.test_serve import Serve

pytestmark = pytest.mark.real


def _vector(codename: str, n: int) -> bytes:
    payload = state_vector(
        codename,
        time=f"2026-12-12T10:00:{n:02d}Z",
        msg_id=f"q1-{n}",
        lat=63.4,
        lon=10.4,
        altitude=0.0,
        speed=1.0,
    )
    return json.dumps(payload).encode()


def _publish_qos1(broker: Broker, topic: str, payloads: list[bytes]) -> None:
    client = paho.Client(
        CallbackAPIVersion.VERSION2, client_id=f"veh-{os.getpid()}", protocol=MQTTProtocolVersion.MQTTv5
    )
    client.connect(broker.host, broker.port)
    client.loop_start()
    try:
        infos = [client.publish(topic, p, qos=1) for p in payloads]
        for info in infos:
            info.wait_for_publish(10)
            assert info.is_published()
    finally:
        client.disconnect()
        client.loop_stop()


def _stored(data: Path, codename: str) -> int:
    with History(f"sqlite:///{data / 'history.sqlite'}") as h:
        return len(h.state_vectors(vehicle=codename))


def test_state_qos_1_keeps_the_vectors_sent_while_the_manager_is_down(
    mosquitto: Broker,  # noqa: F811
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    opts = ("--state-qos", "1", "--no-check-availability", "--no-http")
    first = Serve(mosquitto, data, *opts)
    try:
        loaded = first.mtrr("fleet", "load", str(EXAMPLES / "fleet.ttl"))
        assert loaded.returncode == 0, loaded.stdout + loaded.stderr
    finally:
        assert first.stop() == 0
    # The manager is down; its persistent session holds its subscriptions. QoS 1 vectors sent now
    # must be queued by the broker for it (they were lost when the subscription was QoS 0).
    _publish_qos1(mosquitto, "mtrr/vehicles/NTNU/state", [_vector("NTNU", n) for n in range(20)])
    # An event (always QoS 1) too: a clean stop used to unsubscribe at the broker, losing it as well.
    event = {
        "vehicle": "NTNU",
        "time": "2026-12-12T10:01:00Z",
        "type": "LEAK",
        "severity": "warning",
        "description": "sent while the manager was down",
        "msg_id": "ev-down",
    }
    _publish_qos1(mosquitto, "mtrr/vehicles/NTNU/events", [json.dumps(event).encode()])
    second = Serve(mosquitto, data, *opts)
    try:
        deadline = time.monotonic() + 20
        while _stored(data, "NTNU") < 20 and time.monotonic() < deadline:
            time.sleep(0.2)
    finally:
        assert second.stop() == 0
    assert _stored(data, "NTNU") == 20, (data / "serve.log").read_text()
    with History(f"sqlite:///{data / 'history.sqlite'}") as h:
        assert [e.report.msg_id for e in h.events()] == ["ev-down"]


@pytest.fixture
def mariadb_url() -> Iterator[str]:
    """A fresh database on the real MariaDB (``MTRR_TEST_MYSQL_URL``), dropped afterwards."""
    admin_url = os.environ.get("MTRR_TEST_MYSQL_URL")
    if not admin_url:
        unavailable("MTRR_TEST_MYSQL_URL is not set")
    name = "mtrr_test_" + uuid.uuid4().hex[:12]
    admin = sa.create_engine(admin_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.exec_driver_sql(f"CREATE DATABASE {name} CHARACTER SET utf8mb4")  # our hex name
    except sa.exc.OperationalError as exc:
        admin.dispose()
        unavailable(f"MariaDB cannot be reached: {exc.orig}")
    try:
        yield sa.engine.make_url(admin_url).set(database=name).render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f"DROP DATABASE {name}")
        admin.dispose()


def test_a_store_error_on_one_batch_never_ends_serve_on_mariadb(
    mosquitto: Broker,  # noqa: F811
    tmp_path: Path,
    mariadb_url: str,
) -> None:
    data = tmp_path / "data"
    fleet = tmp_path / "fleet.ttl"
    fleet.write_text(
        "@prefix mtrr: <https://w3id.org/mtrr#> . @prefix xsd: <http://www.w3.org/2001/XMLSchema#> .\n"
        '<https://example.org/v1> a mtrr:AUV ; mtrr:codename "v1" ; mtrr:maxDepth "10"^^xsd:decimal .\n'
        '<https://example.org/V1> a mtrr:AUV ; mtrr:codename "V1" ; mtrr:maxDepth "10"^^xsd:decimal .\n'
    )
    serve = Serve(mosquitto, data, "--history", mariadb_url, "--no-http", "--no-check-availability")
    try:
        loaded = serve.mtrr("fleet", "load", str(fleet))
        assert loaded.returncode == 0, loaded.stdout + loaded.stderr
        # The table as a database created before revision 0004 left it: case-insensitive. v1's and
        # V1's vectors with one msg_id, group-committed together, break its unique key.
        engine = sa.create_engine(mariadb_url)
        with engine.begin() as conn:
            conn.exec_driver_sql(
                "ALTER TABLE state_vectors CONVERT TO CHARACTER SET utf8mb4 COLLATE utf8mb4_general_ci"
            )
        engine.dispose()
        _publish_qos1(mosquitto, "mtrr/vehicles/v1/state", [_vector("v1", 1)])
        _publish_qos1(mosquitto, "mtrr/vehicles/V1/state", [_vector("V1", 1)])
        time.sleep(1.0)
        assert serve.proc.poll() is None, f"mtrr serve ended:\n{serve.log.read_text()}"
        # Still serving: a later vector is stored.
        _publish_qos1(mosquitto, "mtrr/vehicles/v1/state", [_vector("v1", 2)])
        with History(mariadb_url) as h:
            deadline = time.monotonic() + 10
            while len(h.state_vectors(vehicle="v1")) < 2 and time.monotonic() < deadline:
                time.sleep(0.2)
            assert {v.msg_id for v in h.state_vectors(vehicle="v1")} == {"q1-1", "q1-2"}
    finally:
        code = serve.stop() if serve.proc.poll() is None else serve.proc.returncode
    assert code == 0, serve.log.read_text()
