"""The bridge's I/O loop: a pymavlink link on one side, a :class:`~mtrr_kg.transport.base.Transport`
on the other, and the :class:`~mtrr_kg.bridge.mavlink.MavlinkBridge` core between them.

Threads: the loop (:meth:`BridgeRunner.run`) reads the link and ticks the core; the transport's
handlers (on its network thread) feed tasks and control commands. One lock serialises every call
into the core. A task handler returns only once the task is in the state file, so with the MQTT
transport's ``ack_after_handler`` a task the broker saw acknowledged is durable.

Nothing that arrives on the link can stop the loop: garbage is counted by the core (BAD_DATA), and
any other error while decoding or handling one message is logged and counted as ``errors``.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections.abc import Callable
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.bridge.config import BridgeConfig
from mtrr_kg.bridge.mavlink import MavlinkBridge
from mtrr_kg.bridge.reports import Outgoing
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import ConfigError, MessageError
from mtrr_kg.transport.base import Subscription, Transport

log = logging.getLogger(__name__)


def open_link(url: str, *, source_system: int = 255, source_component: int = 190) -> Any:
    """A pymavlink connection for ``url`` (``udpin:HOST:PORT``, ``udpout:…``, ``tcp:…``, a serial
    device…), speaking MAVLink 2 with the common dialect; ConfigError when it cannot be opened."""
    # pymavlink picks the wire version from the environment when the dialect is set: MAVLink 2 is
    # needed for the mission_type and mission_state extension fields.
    os.environ["MAVLINK20"] = "1"
    from pymavlink import mavutil

    mavutil.set_dialect("common")
    try:
        return mavutil.mavlink_connection(
            url, source_system=source_system, source_component=source_component, autoreconnect=True
        )
    except Exception as exc:  # pymavlink raises OSError, ValueError, OverflowError, serial's own…
        raise ConfigError(f"MAVLink link {url!r}: cannot open: {exc}") from None


class BridgeRunner:
    """Runs ``bridge`` between ``link`` (a pymavlink connection) and ``transport``."""

    def __init__(
        self,
        bridge: MavlinkBridge,
        link: Any,
        transport: Transport,
        *,
        clock: Callable[[], float] = time.monotonic,
        poll: float = 0.01,
    ) -> None:
        self.bridge = bridge
        self.link = link
        self.transport = transport
        self.clock = clock
        self.poll = poll
        self.lock = threading.RLock()
        self.errors = 0
        self.refused = 0
        #: Close the link and the transport in :meth:`close` (set by :func:`open_bridge`).
        self.owned = False
        self._stop = threading.Event()
        codename = bridge.codename
        self._subs: list[Subscription] = [
            transport.subscribe(protocol.tasks_topic(codename), self._on_tasks, qos=1),
            transport.subscribe(protocol.control_topic(codename), self._on_control, qos=1),
        ]

    # --- the broker side (the transport's thread) -----------------------------------------------

    def _on_tasks(self, topic: str, payload: bytes) -> None:
        self._from_manager(self.bridge.on_tasks, topic, payload)

    def _on_control(self, topic: str, payload: bytes) -> None:
        self._from_manager(self.bridge.on_control, topic, payload)

    def _from_manager(self, handler: Callable[[str, bytes, float], None], topic: str, payload: bytes) -> None:
        with self.lock:
            try:
                handler(topic, payload, self.clock())
            except MessageError as exc:
                self.refused += 1
                log.warning("bridge %s refused a message: %s", self.bridge.codename, exc)
            # A fresh time: the handler's state file write (fsync) may have taken a while.
            self.bridge.tick(self.clock())
        self.flush()

    # --- the loop ------------------------------------------------------------------------------

    def step(self, timeout: float | None = None) -> int:
        """Wait up to ``timeout`` (default ``poll``) for the link, handle what came, tick, send.

        Returns the number of MAVLink messages read (garbage included).
        """
        n = 0
        try:
            if self.link.select(self.poll if timeout is None else timeout):
                n = self._read()
        except OSError as exc:  # a serial device unplugged, a socket error: retried on the next step
            self.errors += 1
            log.warning("bridge %s: MAVLink link error: %s", self.bridge.codename, exc)
            time.sleep(self.poll)
        with self.lock:
            self.bridge.tick(self.clock())
        self.flush()
        return n

    def _read(self) -> int:
        n = 0
        while n < 1000:  # bounded, so that ticks keep happening under a flood
            try:
                msg = self.link.recv_msg()
            except OSError:
                raise
            except Exception as exc:  # pymavlink raises many kinds on odd bytes: never a crash
                self.errors += 1
                log.warning("bridge %s: undecodable MAVLink input: %s", self.bridge.codename, exc)
                continue
            if msg is None:
                break
            n += 1
            with self.lock:
                try:
                    self.bridge.on_mavlink(msg, self.clock())
                except Exception:
                    self.errors += 1
                    log.exception("bridge %s: message %s not handled", self.bridge.codename, msg.get_type())
        return n

    def flush(self) -> None:
        """Send what the core queued: MAVLink to the vehicle, reports to the broker."""
        with self.lock:
            to_vehicle = self.bridge.take_for_vehicle()
            to_broker = self.bridge.take_for_broker()
        for msg in to_vehicle:
            try:
                self.link.mav.send(msg)
            except OSError as exc:
                self.errors += 1
                log.warning("bridge %s: cannot send %s: %s", self.bridge.codename, msg.get_type(), exc)
        for out in to_broker:
            self._publish(out)

    def _publish(self, out: Outgoing) -> None:
        on_sent = None
        if out.msg_id is not None:
            msg_id = out.msg_id

            def on_sent() -> None:
                with self.lock:
                    self.bridge.acknowledged(msg_id)

        try:
            self.transport.publish(out.topic, out.payload, qos=out.qos, on_sent=on_sent)
        except Exception as exc:  # kept in the state file's unacked reports, sent again on relink
            self.errors += 1
            log.warning("bridge %s: cannot publish on %s: %s", self.bridge.codename, out.topic, exc)

    def run(self, duration: float | None = None) -> None:
        """Step until :meth:`stop` (thread-safe) or ``duration`` seconds."""
        end = None if duration is None else self.clock() + duration
        while not self._stop.is_set() and (end is None or self.clock() < end):
            self.step()

    def stop(self) -> None:
        self._stop.set()

    def close(self) -> None:
        """Unsubscribe; close the link and the transport too when this runner opened them."""
        for sub in self._subs:
            self.transport.unsubscribe(sub)
        self._subs.clear()
        if self.owned:
            self.transport.close()
            self.link.close()

    def summary(self) -> str:
        """One line of counters, for the log and ``mtrr bridge``'s exit message."""
        c = self.bridge.counters
        times = sorted(self.bridge.upload_times)
        median = f", upload median {times[len(times) // 2] * 1000:.1f} ms" if times else ""
        return (
            f"{self.bridge.codename}: {c['messages']} MAVLink messages, {c['bad_data']} garbage, "
            f"{c['other_system']} from other systems, {c['uploads']} uploads ({c['resent']} repeats)"
            f"{median}, {c['state_vectors']} state vectors, {c['duplicate_tasks']} repeated tasks, "
            f"{self.refused} refused messages, {self.errors} errors"
        )


def open_bridge(
    config: BridgeConfig, settings: BrokerSettings, *, client_id: str | None = None
) -> BridgeRunner:
    """A runner for ``config``: its state file loaded, its MAVLink link open, its broker connected.

    The MQTT session is persistent (client id ``mtrr-bridge-{codename}`` by default), and a task is
    acknowledged to the broker only once the state file holds it: tasks sent while the bridge is down
    wait in the broker, and none is lost. :meth:`BridgeRunner.close` closes link and transport.
    Raises ConfigError (state file, link) or TransportError (broker).
    """
    from mtrr_kg.transport.mqtt import MqttTransport

    bridge = MavlinkBridge(config)
    link = open_link(
        config.connect, source_system=config.source_system, source_component=config.source_component
    )
    transport = MqttTransport(
        settings,
        client_id=client_id or f"mtrr-bridge-{config.codename}",
        clean_start=False,
        ack_after_handler=True,
    )
    try:
        transport.connect()
    except Exception:
        link.close()
        raise
    runner = BridgeRunner(bridge, link, transport)
    runner.owned = True
    return runner
