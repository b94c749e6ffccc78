"""``mtrr sim``: run simulated vehicles of a fleet description on an MQTT broker."""

from __future__ import annotations

import signal
from pathlib import Path
from types import FrameType

import click

from mtrr_kg import protocol
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.options import broker_options
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import ConfigError
from mtrr_kg.sim import Faults, SimFleet
from mtrr_kg.sim import mavlink_vehicle as mavlink_vehicles


def parse_silence(values: tuple[str, ...]) -> dict[str, float]:
    """``V:T`` items → {codename: seconds}; ConfigError naming the bad item."""
    out: dict[str, float] = {}
    for item in values:
        codename, sep, seconds = item.rpartition(":")
        try:
            if not sep or not codename:
                raise ValueError
            out[codename] = float(seconds)
        except ValueError:
            raise ConfigError(f"--silence {item!r}: expected CODENAME:SECONDS, e.g. NTNU:600") from None
    return out


def _echo_new(fleet: SimFleet, start: int) -> int:
    """Print the task traffic logged since index ``start``; returns the new index."""
    for entry in fleet.log[start:]:
        if not isinstance(entry.payload, dict):
            continue
        kind = protocol.vehicle_of(entry.topic)
        if entry.direction == "in" and kind[1] == "tasks":
            tasks = entry.payload.get("tasks", [entry.payload])
            for t in tasks:
                click.echo(f"t={entry.t:8.1f}s {kind[0]:>8} <- task {t['task']} ({t['type']})")
        elif entry.direction == "in" and kind[1] == "control":
            click.echo(f"t={entry.t:8.1f}s {kind[0]:>8} <- {entry.payload['command']}")
        elif entry.direction == "out" and kind[1] == "task_status":
            p = entry.payload
            progress = f" {p['progress']:.0f}%" if "progress" in p else ""
            click.echo(f"t={entry.t:8.1f}s {kind[0]:>8} -> {p['status']}{progress} {p['task']}")
    return len(fleet.log)


@click.command("sim")
@click.option(
    "--fleet",
    "fleet_file",
    required=True,
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    help="Fleet description (RDF, e.g. examples/fleet.ttl): one simulated vehicle per mtrr:Vehicle.",
)
@broker_options
@click.option(
    "--speedup",
    default=1.0,
    show_default=True,
    type=click.FloatRange(min=0, min_open=True),
    help="Simulated seconds per real second (reports are stamped with the wall clock when sent).",
)
@click.option(
    "--rate",
    default=1.0,
    show_default=True,
    type=click.FloatRange(min=0),
    help="State vectors per vehicle per simulated second (0: only on REPORT_STATE).",
)
@click.option(
    "--fail-prob",
    default=0.0,
    show_default=True,
    type=click.FloatRange(0, 1),
    help="Probability that a task fails half-way.",
)
@click.option(
    "--fail-task",
    "fail_tasks",
    multiple=True,
    metavar="IRI|CODENAME",
    help="A task IRI, or a vehicle codename, whose tasks always fail (repeatable).",
)
@click.option(
    "--silence",
    multiple=True,
    metavar="V:T",
    help="Vehicle V loses contact T simulated seconds after the start (repeatable).",
)
@click.option(
    "--duplicate-prob",
    default=0.0,
    show_default=True,
    type=click.FloatRange(0, 1),
    help="Probability that a vehicle message is sent twice.",
)
@click.option(
    "--reorder-prob",
    default=0.0,
    show_default=True,
    type=click.FloatRange(0, 1),
    help="Probability that a vehicle message is held back behind the next one.",
)
@click.option(
    "--seed", type=int, default=None, help="Random seed for fault injection (same seed, same faults)."
)
@click.option(
    "--duration", type=click.FloatRange(min=0), default=None, help="Stop after this many simulated seconds."
)
@click.option(
    "--client-id",
    default="mtrr-sim",
    show_default=True,
    envvar="MTRR_SIM_CLIENT_ID",
    help="MQTT client id [MTRR_SIM_CLIENT_ID].",
)
@click.option("--quiet", is_flag=True, help="Do not print the task traffic.")
@click.option(
    "--mavlink",
    "mavlink_specs",
    multiple=True,
    metavar="CODENAME=URL",
    help="Simulate vehicle CODENAME as a MAVLink vehicle on the pymavlink URL (e.g. "
    "BOAT=udpout:127.0.0.1:14550, towards `mtrr bridge mavlink --connect udpin:…`) instead of on the "
    "broker (repeatable).",
)
@click.option(
    "--mavlink-lose-item",
    "lose_items",
    multiple=True,
    type=click.IntRange(min=0),
    metavar="SEQ",
    help="MAVLink vehicles drop the first MISSION_ITEM_INT with this seq of every upload (repeatable).",
)
@click.option(
    "--mavlink-reject-upload",
    "reject_uploads",
    multiple=True,
    metavar="N[:RESULT]",
    help="MAVLink vehicles answer their Nth upload with MISSION_ACK RESULT (default MAV_MISSION_ERROR).",
)
@click.option(
    "--mavlink-refuse-start", is_flag=True, help="MAVLink vehicles refuse MAV_CMD_MISSION_START (DENIED)."
)
@handle_errors
def command(
    fleet_file: Path,
    broker: str,
    username: str | None,
    speedup: float,
    rate: float,
    fail_prob: float,
    fail_tasks: tuple[str, ...],
    silence: tuple[str, ...],
    duplicate_prob: float,
    reorder_prob: float,
    seed: int | None,
    duration: float | None,
    client_id: str,
    quiet: bool,
    mavlink_specs: tuple[str, ...],
    lose_items: tuple[int, ...],
    reject_uploads: tuple[str, ...],
    mavlink_refuse_start: bool,
) -> None:
    """Simulate the vehicles of FLEET on a broker: they take tasks on mtrr/vehicles/{v}/tasks, obey
    mtrr/vehicles/{v}/control, and report task status, state vectors (with plume salinity) and
    events, exactly as real vehicles would. Stops on Ctrl-C or after --duration."""
    from mtrr_kg.plan import parse_fleet, read_rdf
    from mtrr_kg.transport.mqtt import MqttTransport

    graph = read_rdf(fleet_file)
    vehicles = list(parse_fleet(graph).values())
    if not vehicles:
        raise ConfigError(f"{fleet_file}: no vehicles (nodes typed mtrr:Vehicle, mtrr:AUV or mtrr:USV)")
    specs = mavlink_vehicles.parse_specs(mavlink_specs, vehicles, fleet_file)
    mavlink_faults = mavlink_vehicles.MavlinkFaults(
        frozenset(lose_items), mavlink_vehicles.parse_rejects(reject_uploads), mavlink_refuse_start
    )
    faults = Faults(
        fail_prob=fail_prob,
        fail_tasks=frozenset(fail_tasks),
        silence=parse_silence(silence),
        duplicate_prob=duplicate_prob,
        reorder_prob=reorder_prob,
    )
    unknown = set(faults.silence) - {v.codename for v in vehicles}
    if unknown:
        raise ConfigError(f"--silence: no vehicle with codename {', '.join(sorted(unknown))} in {fleet_file}")
    # A restarted simulator is a fresh fleet: it should not receive tasks queued for its last run.
    transport = MqttTransport(
        BrokerSettings.from_env(broker, username), client_id=client_id, clean_start=True
    )
    transport.connect()
    native = [v for v in vehicles if v.codename not in specs]
    fleet = SimFleet(transport, native, state_rate_hz=rate, seed=seed, faults=faults, log_state_vectors=False)
    mav = mavlink_vehicles.start_for_fleet(specs, vehicles, graph, mavlink_faults, speedup=speedup)
    names = ", ".join(
        f"{v.codename} ({v.kind}{', MAVLink' if v.codename in specs else ''})" for v in vehicles
    )
    click.echo(f"simulating {names} on {broker}, x{speedup:g}", err=True)

    def stop(signum: int, frame: FrameType | None) -> None:
        fleet.stop()

    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    printed = 0

    def on_tick(f: SimFleet) -> None:
        nonlocal printed
        if not quiet:
            printed = _echo_new(f, printed)

    try:
        fleet.run(speedup, duration=duration, on_tick=on_tick)
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        for runner, thread in mav:
            runner.stop()
            thread.join(5)
        fleet.close()
        transport.close()
    sent = len(fleet.sent())
    click.echo(f"stopped at t={fleet.t:.1f}s (simulated); {sent} messages sent", err=True)
    for runner, _ in mav:
        v = runner.vehicle
        click.echo(
            f"{v.codename} (MAVLink system {v.system_id}): {v.uploads} mission uploads, "
            f"{runner.sent} MAVLink messages sent",
            err=True,
        )
