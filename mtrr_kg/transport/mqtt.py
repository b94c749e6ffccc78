"""The MQTT transport (paho-mqtt 2.x, MQTT v5): the same topics and payloads as the in-process bus.

Contract, beyond :class:`~mtrr_kg.transport.base.Transport`:

- **Threads.** paho's network thread (``loop_start``) runs every handler. Handlers must be quick and must
  not wait for other MQTT traffic; ``publish`` and ``subscribe`` may be called from a handler.
- **QoS.** The caller passes the QoS (see ``mtrr_kg.protocol.QOS``: 1 for tasks, control, task status,
  events, operator commands and replies; 0 for state vectors). Topics and filters ending in ``/state``
  always use ``state_qos`` (default 0), so the high-rate stream stays cheap unless configured otherwise.
- **Sessions.** With ``clean_start=False`` (the default) and ``session_expiry`` seconds, the broker keeps
  the client's subscriptions and queues QoS 1 messages while it is away, and delivers them when a client
  with the same ``client_id`` comes back. QoS 1 messages published while the connection is down are
  queued in the client and sent on reconnect; QoS 0 ones are dropped and counted in ``dropped``.
- **Early messages.** A resumed session delivers its queue right after connecting, possibly before the
  handlers are subscribed. A message that matches no handler yet is kept (unacknowledged under
  ``ack_after_handler``) and handed, in arrival order, to the first handler subscribed for it. So
  ``connect`` then ``subscribe`` loses nothing. QoS 0 and QoS 1 messages are kept apart, up to
  ``MAX_EARLY_MESSAGES`` each (the oldest dropped beyond, with a warning): a flood of state vectors
  during a slow start cannot push out a task status.
- **Reconnect.** paho reconnects with exponential backoff (``reconnect_delay_set``, 1 s up to 30 s);
  on every (re)connection every subscription is re-sent.
- **Acknowledgement.** By default a QoS 1 message is acknowledged when its handlers have run. With
  ``ack_after_handler=True`` (paho ``manual_ack``) it is acknowledged only if every handler *returned*
  (or raised :class:`~mtrr_kg.errors.MessageError`: a malformed message would fail again); if a handler
  raised anything else the message stays unacknowledged, and the broker delivers it again after the next
  reconnection. A manager that commits to its history inside the handler thus gets
  "acknowledged ⇒ durable". Unacknowledged messages count against the broker's in-flight window.
- **Deferred acknowledgement.** Under ``ack_after_handler`` a handler may call :meth:`defer_ack` and
  take the acknowledgement of the QoS 1 message it is handling: the message is then acknowledged when
  the token's ``ack()`` is called (after a group commit), whatever the handler did, or never after
  ``abandon()``. Acknowledgements go out in delivery order (MQTT 5.0 §4.6; see
  :mod:`mtrr_kg.transport.acks`): one held for a commit holds back those delivered after it. On a lost
  connection the held tokens are forgotten (the broker delivers those messages again). The broker
  sends at most its in-flight window (Mosquitto's ``max_inflight_messages``, 20 by default) of
  unacknowledged messages, so the holder must commit at the end of each burst: :meth:`more_waiting`
  tells it when.
- **Errors.** A bad URL is a ConfigError; ``connect`` raises TransportError when the broker cannot be
  reached, refuses the credentials, or does not answer within ``timeout``.
"""

from __future__ import annotations

import inspect
import logging
import queue
import select
import socket
import ssl
import struct
import threading
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any
from urllib.parse import urlsplit

import paho.mqtt.client as paho
from paho.mqtt.enums import CallbackAPIVersion, MQTTErrorCode, MQTTProtocolVersion
from paho.mqtt.packettypes import PacketTypes
from paho.mqtt.properties import Properties
from paho.mqtt.reasoncodes import ReasonCode

from mtrr_kg import redaction
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import ConfigError, MessageError, TransportError
from mtrr_kg.transport.acks import AckSlot, OrderedAcks
from mtrr_kg.transport.base import AckToken, Handler, Subscription, Transport, encode, topic_matches

log = logging.getLogger(__name__)

DEFAULT_PORTS = {"mqtt": 1883, "mqtts": 8883}
#: Messages kept while no handler matches them yet (see the module docstring).
MAX_EARLY_MESSAGES = 10_000
#: Topics whose handlers are remembered (see ``MqttTransport._routes``); the table is emptied when full.
MAX_ROUTES = 65_536
#: A PUBACK without reason code or properties (success; MQTT 5.0 §3.4.2.1): type 4, length 2, packet id.
_PUBACK = struct.Struct("!BBH")
_PUBACK_TYPE = 0x40


@dataclass(frozen=True)
class BrokerAddress:
    """A parsed broker URL."""

    host: str
    port: int
    tls: bool


def parse_broker_url(url: str) -> BrokerAddress:
    """``mqtt://host[:port]`` or ``mqtts://host[:port]`` (TLS); ConfigError for anything else."""
    parts = urlsplit(url)
    url = redaction.url(url)  # every message below repeats the URL: never its password
    if parts.scheme not in DEFAULT_PORTS:
        raise ConfigError(f"broker URL {url!r}: scheme must be mqtt:// or mqtts://")
    if parts.username or parts.password:
        raise ConfigError(
            f"broker URL {url!r}: credentials do not belong in the URL",
            hint="set MTRR_BROKER_USERNAME and MTRR_BROKER_PASSWORD",
        )
    if not parts.hostname:
        raise ConfigError(f"broker URL {url!r}: no host")
    if parts.path not in ("", "/") or parts.query or parts.fragment:
        raise ConfigError(f"broker URL {url!r}: only scheme, host and port are allowed")
    try:
        port = parts.port or DEFAULT_PORTS[parts.scheme]
    except ValueError:
        raise ConfigError(f"broker URL {url!r}: bad port") from None
    return BrokerAddress(parts.hostname, port, parts.scheme == "mqtts")


def _packet_queue_of(client: paho.Client) -> Callable[..., Any] | None:
    """paho's private ``_packet_queue(command, packet, mid, qos)`` of ``client``, when this paho has
    one taking these arguments; None (logged) otherwise, and the PUBACKs go out one ``ack()`` each."""
    queue: Callable[..., Any] | None = getattr(client, "_packet_queue", None)
    try:
        if queue is not None and callable(queue):
            inspect.signature(queue).bind(_PUBACK_TYPE, b"", 1, 1)
            return queue
    except (TypeError, ValueError):  # another signature, or none to read
        pass
    log.info("this paho-mqtt has no usable _packet_queue: PUBACKs go out one ack() per message")
    return None


def _is_state(pattern: str) -> bool:
    return pattern.endswith("/state")


class MqttTransport(Transport):
    """Transport over an MQTT v5 broker. Call :meth:`connect` before use; :meth:`close` at the end."""

    def __init__(
        self,
        settings: BrokerSettings,
        *,
        client_id: str,
        clean_start: bool = False,
        session_expiry: int = 3600,
        state_qos: int = 0,
        ack_after_handler: bool = False,
    ) -> None:
        self.settings = settings
        self.address = parse_broker_url(settings.url)
        self.client_id = client_id
        self.clean_start = clean_start
        self.session_expiry = session_expiry
        self.state_qos = state_qos
        self.ack_after_handler = ack_after_handler
        #: Counters: messages delivered to handlers, published, dropped (QoS 0 while disconnected).
        self.received = 0
        self.published = 0
        self.dropped = 0
        self._subs: list[Subscription] = []
        #: topic → the handlers of the subscriptions matching it (cleared when these change): a
        #: fleet's topics recur with every message, and matching each against every pattern twice per
        #: message was a tenth of the transport's own time.
        self._routes: dict[str, list[Handler]] = {}
        self._lock = threading.Lock()
        self._connected = threading.Event()
        self._answered = threading.Event()  # the first CONNACK, accepted or not
        self._connect_result: ReasonCode | None = None
        self._pending_subacks: dict[int, threading.Event] = {}
        # Delivery is serialized, so that early messages replayed by subscribe() keep their order.
        self._deliver = threading.RLock()
        # Early messages by QoS (0, 1-2), each with its arrival number, so that both replay in order.
        self._early: tuple[deque[tuple[int, paho.MQTTMessage]], ...] = (
            deque(maxlen=MAX_EARLY_MESSAGES),
            deque(maxlen=MAX_EARLY_MESSAGES),
        )
        self._early_seq = 0
        self._early_dropped = 0
        self._local = threading.local()
        self._closed = False
        self._sent_lock = threading.Lock()
        self._on_sent: dict[int, Callable[[], None]] = {}
        self._acks: queue.SimpleQueue[int | None] = queue.SimpleQueue()
        #: PUBACKs of received QoS 1 messages, in delivery order (used under ack_after_handler).
        self.pubacks = OrderedAcks(self._send_puback, self._send_pubacks)
        self._callback_thread = threading.Thread(
            target=self._run_callbacks, name=f"mqtt-sent-{client_id}", daemon=True
        )
        self._callback_thread.start()
        self._session_present = False
        self._client = paho.Client(
            CallbackAPIVersion.VERSION2,
            client_id=client_id,
            protocol=MQTTProtocolVersion.MQTTv5,
            manual_ack=ack_after_handler,
        )
        self._client.reconnect_delay_set(min_delay=1, max_delay=30)
        self._client.max_queued_messages_set(0)  # unbounded client queue while offline
        if settings.username is not None:
            self._client.username_pw_set(settings.username, settings.password)
        if self.address.tls:
            self._client.tls_set(ca_certs=settings.ca_file, cert_reqs=ssl.CERT_REQUIRED)
        self._client.on_connect = self._on_connect
        self._client.on_disconnect = self._on_disconnect
        self._client.on_message = self._on_message
        self._client.on_subscribe = self._on_subscribe
        self._client.on_publish = self._on_publish
        #: paho's private packet queue, when this paho has it (checked at :meth:`connect`): the
        #: one-write path of :meth:`_send_pubacks`; None means one ``ack()`` per message.
        self._queue_packet: Callable[..., Any] | None = None

    # --- connection -----------------------------------------------------------------------------

    @property
    def url(self) -> str:
        return self.settings.url

    @property
    def connected(self) -> bool:
        return self._client.is_connected()

    def connect(self, timeout: float = 10.0) -> None:
        """Connect and start the network thread; TransportError if not connected within ``timeout``."""
        properties = Properties(PacketTypes.CONNECT)  # type: ignore[no-untyped-call]
        properties.SessionExpiryInterval = self.session_expiry
        self._client.connect_timeout = timeout
        try:
            self._client.connect(
                self.address.host,
                self.address.port,
                keepalive=30,
                clean_start=self.clean_start,
                properties=properties,
            )
        except (OSError, ssl.SSLError) as exc:
            raise TransportError(f"cannot reach the MQTT broker at {self.url}: {exc}") from None
        self._queue_packet = _packet_queue_of(self._client)
        self._client.loop_start()
        answered = self._answered.wait(timeout)
        result = self._connect_result
        if answered and result is not None and not result.is_failure:
            return
        self._client.disconnect()
        self._client.loop_stop()
        if result is not None and result.is_failure:
            hint = "check MTRR_BROKER_USERNAME / MTRR_BROKER_PASSWORD" if result.value in (134, 135) else None
            raise TransportError(f"MQTT broker at {self.url} refused the connection: {result}", hint=hint)
        raise TransportError(f"MQTT broker at {self.url} did not answer within {timeout} s")

    def close(self) -> None:
        """Disconnect cleanly; the broker keeps the session for ``session_expiry`` seconds."""
        if self._closed:
            return
        self._closed = True
        self._client.disconnect()
        self._client.loop_stop()
        self._acks.put(None)  # after the acknowledgements already received: they run first
        self._callback_thread.join(timeout=5)

    def __enter__(self) -> MqttTransport:
        if not self.connected:
            self.connect()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- Transport ----------------------------------------------------------------------------------

    def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | bytes,
        qos: int = 1,
        on_sent: Callable[[], None] | None = None,
    ) -> None:
        """Queue ``payload`` in the client; QoS 0 messages are dropped (and counted) while offline.

        ``on_sent`` runs on paho's network thread when the broker acknowledged a QoS 1 message (or a
        QoS 0 one was written out); a QoS 0 message dropped offline never calls it."""
        if _is_state(topic):
            qos = self.state_qos
        # Hold the lock across publish and registration: the acknowledgement may arrive on the network
        # thread before publish() returns, and must find its callback.
        with self._sent_lock:
            info = self._client.publish(topic, encode(payload), qos=qos)
            if info.rc == MQTTErrorCode.MQTT_ERR_NO_CONN:
                if qos == 0:
                    self.dropped += 1
                    return
            elif info.rc != MQTTErrorCode.MQTT_ERR_SUCCESS:
                raise TransportError(f"publish on {topic} failed: {paho.error_string(info.rc)}")
            if on_sent is not None:
                self._on_sent[info.mid] = on_sent
        self.published += 1

    def _on_publish(
        self, client: paho.Client, userdata: Any, mid: int, reason: ReasonCode, properties: Properties
    ) -> None:
        # paho calls this holding its own message lock: running the callback here (it takes the
        # manager's lock) could deadlock with a thread that holds the manager's lock and publishes.
        # Hand the acknowledgement to the callback thread instead.
        self._acks.put(mid)

    def _run_callbacks(self) -> None:
        while True:
            mid = self._acks.get()
            if mid is None:
                return
            with self._sent_lock:  # publish() registers under this lock before we can look
                callback = self._on_sent.pop(mid, None)
            if callback is not None:
                try:
                    callback()
                except Exception:  # a failing callback must not stop the others
                    log.exception("on_sent callback for message %d failed", mid)

    def subscribe(self, pattern: str, handler: Handler, qos: int = 1, timeout: float = 10.0) -> Subscription:
        """Subscribe and, when connected and not called from a handler, wait for the broker's SUBACK."""
        if _is_state(pattern):
            qos = self.state_qos
        sub = Subscription(pattern, handler, qos)
        with self._deliver:
            with self._lock:
                first = all(s.pattern != pattern for s in self._subs)
                self._subs.append(sub)
                self._routes = {}
            # Messages that came before any handler for them (a resumed session's queue) go first.
            early = sorted(
                (e for kept in self._early for e in kept if topic_matches(pattern, e[1].topic)),
                key=lambda e: e[0],
            )
            if early:
                taken = {n for n, _ in early}
                self._early = tuple(
                    deque((e for e in kept if e[0] not in taken), maxlen=MAX_EARLY_MESSAGES)
                    for kept in self._early
                )
                for _, message in early:
                    self._dispatch(message)
        if first and self.connected:
            in_handler = getattr(self._local, "delivering", False)
            on_network = threading.current_thread() is self._network_thread()
            self._send_subscribe(pattern, qos, wait=not (in_handler or on_network), timeout=timeout)
        return sub

    def unsubscribe(self, subscription: Subscription, *, keep_session: bool = False) -> None:
        """Remove the handler; the last one for its pattern also unsubscribes at the broker, unless
        ``keep_session``: then the session keeps the subscription and the broker queues QoS 1 messages
        for the next connection with this client id (messages that arrive before :meth:`close` find no
        handler, stay unacknowledged and are delivered again then)."""
        with self._lock:
            before = len(self._subs)
            self._subs = [s for s in self._subs if s.id != subscription.id]
            self._routes = {}
            last = before != len(self._subs) and all(s.pattern != subscription.pattern for s in self._subs)
        if last and not keep_session:
            self._client.unsubscribe(subscription.pattern)

    # --- internals -----------------------------------------------------------------------------------

    def _network_thread(self) -> threading.Thread | None:
        thread: threading.Thread | None = getattr(self._client, "_thread", None)
        return thread

    def _send_subscribe(self, pattern: str, qos: int, *, wait: bool, timeout: float) -> None:
        done = threading.Event()
        with self._lock:
            rc, mid = self._client.subscribe(pattern, qos=qos)
            if rc != MQTTErrorCode.MQTT_ERR_SUCCESS or mid is None:
                if rc == MQTTErrorCode.MQTT_ERR_NO_CONN:
                    return  # re-sent by _on_connect
                raise TransportError(f"subscribe to {pattern} failed: {paho.error_string(rc)}")
            self._pending_subacks[mid] = done
        if wait and not done.wait(timeout):
            if self._session_present:
                # The broker kept this subscription in the resumed session and is already delivering
                # it; the SUBACK is only queued behind that backlog (a restart under load).
                log.warning("no SUBACK for %s within %g s; the resumed session has it", pattern, timeout)
                return
            raise TransportError(f"broker at {self.url} did not acknowledge the subscription to {pattern}")

    def _on_connect(
        self,
        client: paho.Client,
        userdata: Any,
        flags: paho.ConnectFlags,
        reason: ReasonCode,
        properties: Properties | None,
    ) -> None:
        self._connect_result = reason
        self._answered.set()
        if reason.is_failure:
            log.error("MQTT broker %s refused the connection: %s", self.url, reason)
            return
        sock = client.socket()
        if isinstance(sock, socket.socket):
            # Nagle's algorithm holds a small PUBLISH back until the previous segment is ACKed: with
            # delayed ACKs that adds ~40 ms per QoS 1 hand-over. Messages here are small and urgent.
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        with self._lock:
            patterns = {s.pattern: s.qos for s in self._subs}
        for pattern, qos in patterns.items():
            self._send_subscribe(pattern, qos, wait=False, timeout=0)
        self._session_present = bool(flags.session_present)
        log.info("connected to %s (session present: %s)", self.url, flags.session_present)
        self._connected.set()

    def _on_disconnect(
        self,
        client: paho.Client,
        userdata: Any,
        flags: paho.DisconnectFlags,
        reason: ReasonCode,
        properties: Properties | None,
    ) -> None:
        # Packet ids of the old connection mean nothing on the next one; the broker redelivers.
        self.pubacks.forget()
        if not self._closed:
            log.warning("disconnected from %s (%s); reconnecting", self.url, reason)

    def _on_subscribe(
        self,
        client: paho.Client,
        userdata: Any,
        mid: int,
        reasons: list[ReasonCode],
        properties: Properties | None,
    ) -> None:
        with self._lock:
            done = self._pending_subacks.pop(mid, None)
        for r in reasons:
            if r.is_failure:
                log.error("broker refused a subscription: %s", r)
        if done is not None:
            done.set()

    def _on_message(self, client: paho.Client, userdata: Any, message: paho.MQTTMessage) -> None:
        with self._deliver:
            handlers = self._handlers(message.topic)
            if not handlers:
                kept = self._early[min(message.qos, 1)]
                if len(kept) == kept.maxlen:
                    # Once, then every 1,000: a warning per message would slow a start under load.
                    if self._early_dropped % 1000 == 0:
                        log.warning(
                            "no handler for %s yet; dropping the oldest early QoS %d message (%d so far)",
                            message.topic,
                            message.qos,
                            self._early_dropped + 1,
                        )
                    self._early_dropped += 1
                self._early_seq += 1
                kept.append((self._early_seq, message))
                return
            self._dispatch(message, handlers)

    def _handlers(self, topic: str) -> list[Handler]:
        """The handlers of the subscriptions matching ``topic``, in subscription order."""
        with self._lock:
            found = self._routes.get(topic)
            if found is None:
                found = [s.handler for s in self._subs if topic_matches(s.pattern, topic)]
                if len(self._routes) >= MAX_ROUTES:  # topics are untrusted: the table stays bounded
                    self._routes = {}
                self._routes[topic] = found
            return found

    def defer_ack(self) -> AckToken | None:
        """From a handler: the token of the QoS 1 message being delivered (see the module docstring);
        None for QoS 0, without ``ack_after_handler``, or outside a delivery."""
        slot: AckSlot | None = getattr(self._local, "slot", None)
        if slot is None:
            return None
        self._local.deferred = True
        return slot

    def more_waiting(self) -> bool:
        """Whether the socket already holds more bytes (paho reads exactly one packet at a time, so
        these are further packets: usually the next messages of a burst)."""
        sock = self._client.socket()
        if sock is None:
            return False
        pending = getattr(sock, "pending", None)  # TLS: bytes decrypted but not yet read
        if pending is not None and pending() > 0:
            return True
        try:
            readable, _, _ = select.select([sock], [], [], 0)
        except (OSError, ValueError):  # closed meanwhile
            return False
        return bool(readable)

    def _send_puback(self, mid: int, qos: int) -> None:
        self._client.ack(mid, qos)

    def ack_all(self, tokens: Iterable[AckToken]) -> None:
        """Acknowledge a group commit's tokens together: their PUBACKs, in order, go out in one
        socket write (see :meth:`_send_pubacks`) instead of one write, and one wake-up of paho's
        network thread, per message."""
        slots = list(tokens)
        if all(isinstance(t, AckSlot) and t.belongs_to(self.pubacks) for t in slots):
            self.pubacks.release_many(slots)  # type: ignore[arg-type]
        else:  # not all ours (cannot happen through defer_ack): one by one
            super().ack_all(slots)

    def _send_pubacks(self, acks: list[tuple[int, int]]) -> None:
        """Several PUBACKs as one queued packet of paho's. paho has no public call for that: its
        ``_packet_queue`` (what its own ``ack()`` uses, paho 2.0-2.2; pyproject pins paho below 2.3,
        and :meth:`connect` checks it is there) takes the bytes of the PUBACKs side by side, which
        the broker reads as the packets they are. Without it, for a QoS other than 1, or when it
        raises (it is then not used again on this transport), one ``ack()`` per message: a failure
        of the one-write path loses no acknowledgement."""
        queue = self._queue_packet
        if queue is not None and all(qos == 1 for _, qos in acks):
            data = b"".join(_PUBACK.pack(_PUBACK_TYPE, 2, mid) for mid, _ in acks)
            try:
                queue(_PUBACK_TYPE, data, acks[0][0], 1)
                return
            except Exception:
                self._queue_packet = None
                log.warning(
                    "paho's packet queue refused %d PUBACKs; sending one ack() per message from now on",
                    len(acks),
                    exc_info=True,
                )
        for mid, qos in acks:
            self._client.ack(mid, qos)

    def _dispatch(self, message: paho.MQTTMessage, handlers: list[Handler] | None = None) -> None:
        """Run the matching handlers (the caller holds ``_deliver``), then acknowledge if asked to."""
        topic = message.topic
        if handlers is None:
            handlers = self._handlers(topic)
        ok = True
        manual = self.ack_after_handler and message.qos > 0
        slot = self.pubacks.enter(message.mid, message.qos) if manual else None
        # Saved and restored: subscribe() from a handler replays early messages through here.
        before = (getattr(self._local, "delivering", False), getattr(self._local, "slot", None),
                  getattr(self._local, "deferred", False))  # fmt: skip
        self._local.delivering, self._local.slot, self._local.deferred = True, slot, False
        try:
            for handler in handlers:
                try:
                    handler(topic, bytes(message.payload))
                except MessageError as exc:
                    log.warning("refused message on %s: %s", topic, exc)
                except Exception:
                    ok = False
                    log.exception("handler failed on %s; message left unacknowledged", topic)
            deferred = self._local.deferred
        finally:
            self._local.delivering, self._local.slot, self._local.deferred = before
        self.received += 1
        if slot is not None and not deferred:
            if ok:
                slot.ack()
            else:
                slot.abandon()
