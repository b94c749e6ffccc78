"""``mtrr watch``: follow a running ``mtrr serve`` live — its notifications and events, one line each."""

from __future__ import annotations

import json
import os
import queue
import signal
import time
from types import FrameType

import click

from mtrr_kg import protocol
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.options import broker_options
from mtrr_kg.cli.output import format_option
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import MessageError
from mtrr_kg.model import Notification
from mtrr_kg.notifications import one_line


@click.command("watch")
@broker_options
@click.option("--mission", help="Only the notifications about this mission.")
@format_option(
    "table",
    "json",
    help="table: one readable line per notification; json: one JSON object per line (JSON Lines).",
)
@click.option("--count", type=click.IntRange(min=1), default=None, help="Stop after this many lines.")
@click.option(
    "--duration",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="Stop after this many seconds (default: until Ctrl-C / SIGTERM).",
)
@handle_errors
def command(
    broker: str,
    username: str | None,
    mission: str | None,
    output_format: str,
    count: int | None,
    duration: float | None,
) -> None:
    """Print the notifications of a running `mtrr serve` as they come, one line each: missions
    started, refused, paused, aborted and ended, task failures, vehicle events, inferred events
    raised and cleared, reassignment proposals, refused reports. Reads mtrr/operator/notifications;
    sends nothing. Exit 0 when stopped (Ctrl-C, --count, --duration)."""
    from mtrr_kg.transport.mqtt import MqttTransport

    inbox: queue.Queue[Notification | str] = queue.Queue()

    def on_message(topic: str, payload: bytes) -> None:
        try:
            inbox.put(protocol.parse_notification(payload))
        except MessageError as exc:  # never a traceback for a bad message: say so, go on
            inbox.put(f"refused a message on {topic}: {exc}")

    transport = MqttTransport(
        BrokerSettings.from_env(broker, username),
        client_id=f"mtrr-watch-{os.getpid()}",
        clean_start=True,
        session_expiry=0,
    )
    transport.connect()
    stopping = False

    def stop(signum: int, frame: FrameType | None) -> None:
        nonlocal stopping
        stopping = True

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    printed = 0
    try:
        transport.subscribe(protocol.NOTIFICATIONS, on_message, qos=1)
        click.echo(f"mtrr watch: watching {protocol.NOTIFICATIONS} on {broker}", err=True)
        deadline = None if duration is None else time.monotonic() + duration
        while not stopping and (count is None or printed < count):
            if deadline is not None and time.monotonic() >= deadline:
                break
            try:
                item = inbox.get(timeout=0.1)
            except queue.Empty:
                continue
            if isinstance(item, str):
                click.echo(f"mtrr watch: {item}", err=True)
                continue
            if mission is not None and item.mission != mission:
                continue
            if output_format == "json":
                click.echo(json.dumps(protocol.notification_message(item), ensure_ascii=False))
            else:
                click.echo(one_line(item))
            printed += 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        transport.close()
