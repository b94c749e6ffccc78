"""``mtrr bridge``: vehicles that speak another protocol join the fleet (docs/bridges.md)."""

from __future__ import annotations

import signal
import threading
from pathlib import Path
from types import FrameType

import click

from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.options import broker_options
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import ConfigError


@click.group("bridge")
def command() -> None:
    """Bridges between the manager's protocol and a vehicle's own (MAVLink)."""


@command.command("mavlink")
@click.option("--codename", default=None, help="The vehicle's codename in the fleet (its MQTT topics).")
@click.option(
    "--connect",
    default=None,
    metavar="URL",
    help="MAVLink link as pymavlink takes it: udpin:127.0.0.1:14550, udpout:HOST:PORT, tcp:HOST:PORT, "
    "or a serial device.",
)
@click.option(
    "--fleet",
    "fleet_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Fleet description: the vehicle's class (AUV/USV), capabilities and mtrr:mavlinkSystemId.",
)
@click.option(
    "--system-id",
    type=click.IntRange(1, 255),
    default=None,
    help="MAVLink system id of the vehicle [default: from --fleet, else the first HEARTBEAT].",
)
@click.option(
    "--kind",
    type=click.Choice(["AUV", "USV"]),
    default=None,
    help="Vehicle class [default: from --fleet, else the HEARTBEAT's MAV_TYPE].",
)
@click.option(
    "--abort-action",
    type=click.Choice(["rtl", "hold"]),
    default="rtl",
    show_default=True,
    help="What ABORT makes the vehicle do: return to launch, or hold position.",
)
@click.option(
    "--rate",
    type=click.FloatRange(min=0),
    default=1.0,
    show_default=True,
    help="State vectors per second at most (0: only on REPORT_STATE).",
)
@click.option(
    "--heartbeat-timeout",
    type=click.FloatRange(min=0, min_open=True),
    default=3.0,
    show_default=True,
    help="Seconds without a HEARTBEAT after which the bridge falls silent.",
)
@click.option(
    "--state-file",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="The bridge's state (tasks seen, task in progress) [default: ./mtrr-bridge-CODENAME.json].",
)
@click.option(
    "--config",
    "config_file",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="A TOML file with one [[vehicle]] table per vehicle (instead of --codename/--connect).",
)
@broker_options
@click.option("--duration", type=click.FloatRange(min=0), default=None, help="Stop after this many seconds.")
@handle_errors
def mavlink_command(
    codename: str | None,
    connect: str | None,
    fleet_file: Path | None,
    system_id: int | None,
    kind: str | None,
    abort_action: str,
    rate: float,
    heartbeat_timeout: float,
    state_file: Path | None,
    config_file: Path | None,
    broker: str,
    username: str | None,
    duration: float | None,
) -> None:
    """Bridge MAVLink vehicles (ArduSub, ArduRover boats, PX4) into the fleet: tasks become uploaded
    missions, telemetry becomes state vectors. One vehicle per --codename/--connect, or several
    with --config. Stops on Ctrl-C or after --duration, printing its counters."""
    from mtrr_kg.bridge.config import BridgeConfig, describe_from_fleet, load_config
    from mtrr_kg.bridge.runner import BridgeRunner, open_bridge

    if config_file is not None:
        if codename or connect:
            raise ConfigError("--config replaces --codename and --connect: give one or the other")
        top, configs = load_config(config_file)
        broker = top.get("broker", broker)
    else:
        if not codename or not connect:
            raise ConfigError("--codename and --connect are needed (or --config FILE)")
        config = BridgeConfig(
            codename=codename,
            connect=connect,
            system_id=system_id,
            kind=kind,
            abort_action="hold" if abort_action == "hold" else "rtl",
            state_rate_hz=rate,
            heartbeat_timeout=heartbeat_timeout,
            state_file=state_file or Path(f"mtrr-bridge-{codename}.json"),
        )
        configs = [describe_from_fleet(config, fleet_file) if fleet_file is not None else config]
    settings = BrokerSettings.from_env(broker, username)
    runners: list[BridgeRunner] = []
    try:
        for c in configs:
            runners.append(open_bridge(c, settings))
            who = f"MAVLink system {c.system_id}" if c.system_id else "the first MAVLink system heard"
            click.echo(f"bridging {c.codename} ({who}) on {c.connect} to {broker}", err=True)

        def stop(signum: int, frame: FrameType | None) -> None:
            for r in runners:
                r.stop()

        previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        threads = [
            threading.Thread(target=r.run, args=(duration,), name=f"bridge-{r.bridge.codename}", daemon=True)
            for r in runners
        ]
        for t in threads:
            t.start()
        try:
            while any(t.is_alive() for t in threads):
                for t in threads:
                    t.join(0.2)
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)
    finally:
        for r in runners:
            r.stop()
            r.close()
            click.echo(f"stopped: {r.summary()}", err=True)
