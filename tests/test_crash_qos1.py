"""Kill -9 of ``mtrr serve`` on the durable fast path (issue 20, item 1): state vectors published at
QoS 1 are group-committed and acknowledged only after their commit, so none the broker took from the
vehicles is lost, however often the manager dies, and none is stored twice.

``mtrr serve`` runs with its defaults (``--state-qos 1``, ``--intake-batch 200``) as a child process on a
private Mosquitto; the simulated fleet publishes its state vectors at QoS 1 and logs each one it sent.
Once the fleet has stopped, every vector it sent must be in the history (the broker redelivers the
ones the killed manager had received but not acknowledged), each exactly once.
"""

from __future__ import annotations

import random
import time
from pathlib import Path

import pytest

from mtrr_kg.testing import wait_until
from tests.mosquitto import Broker, mosquitto
from tests.reliability import ServeProcess, SimThread, figure, history_ids, size

__all__ = ["mosquitto"]

STATE = "mtrr/vehicles/+/state"


def _sent(sim: SimThread) -> set[tuple[str, str]]:
    """(vehicle, msg_id) of every state vector the simulator published."""
    out = set()
    for entry in sim.fleet.sent(STATE):
        if isinstance(entry.payload, dict):
            out.add((str(entry.payload["vehicle"]), str(entry.payload["msg_id"])))
    return out


@pytest.mark.slow
@pytest.mark.real
def test_sigkill_loses_no_state_vector_sent_at_qos1(mosquitto: Broker, tmp_path: Path) -> None:
    kills = size(3, 20)
    rng = random.Random(20261224)
    # Unregistered vehicles' vectors are stored too: no mission is needed to exercise the intake.
    serve = ServeProcess(mosquitto.url, tmp_path, extra=("--accept-unregistered",))
    serve.start()
    sim = SimThread(mosquitto.url, rate_hz=size(25, 100), speedup=10.0)
    sim.transport.state_qos = 1  # the vehicles publish their vectors at QoS 1, as the manager takes them
    sim.fleet.log_state_vectors = True
    sim.start()
    sqlite = tmp_path / "data" / "history.sqlite"
    seen: set[tuple[str, str]] = set()
    try:
        for _ in range(kills):
            time.sleep(rng.uniform(0.5, 1.5))
            serve.kill()
            n, stored = history_ids(sqlite, "state_vectors")
            assert n == len(stored), "a state vector stored twice"
            assert seen <= stored, "a committed state vector disappeared"
            seen = stored
            serve.start()
        sim.fleet.stop()
        time.sleep(0.5)  # the simulator's last publications reach the broker
        sent = _sent(sim)
        assert len(sent) > 100, "the simulator sent almost nothing"
        # What the killed manager held uncommitted, and what arrived while it was down, is delivered
        # again (or queued) by the broker: the manager stores it once it is back.
        try:
            wait_until(lambda: sent <= history_ids(sqlite, "state_vectors")[1], 60, "every vector sent")
        except AssertionError:
            # Say which: a lost vector, or a manager still draining the broker's queue when the wait ended.
            missing = sent - history_ids(sqlite, "state_vectors")[1]
            raise AssertionError(
                f"{len(missing)} of {len(sent)} vectors sent not stored after 60 s "
                f"(first: {sorted(missing)[:5]}); the manager alive: {serve.alive}; its log ends:\n"
                + serve.tail(15)
            ) from None
    finally:
        sim.stop()
        serve.stop()
    n, stored = history_ids(sqlite, "state_vectors")
    assert n == len(stored), "a state vector stored twice"
    assert sent <= stored, f"state vectors lost: {sorted(sent - stored)[:5]}"
    figure("crash_qos1.state_vectors_sent", len(sent))
    figure("crash_qos1.sigkills_survived", kills)
