"""``mtrr serve``: the long-running manager on an MQTT broker."""

from __future__ import annotations

import json
import logging
import signal
import sys
import threading
import time
from types import FrameType

import click

from mtrr_kg import limits, redaction
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.options import broker_options, store_options
from mtrr_kg.clock import DEFAULT_FUTURE_TOLERANCE, FutureStamps
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import InputError
from mtrr_kg.notifications import mission_logger
from mtrr_kg.web.admission import (
    DEFAULT_BUSY_CPU,
    DEFAULT_BUSY_DUTY,
    DEFAULT_BUSY_RATE,
    DEFAULT_BUSY_RUNNING,
)


class JsonFormatter(logging.Formatter):
    """One JSON object per log line (time, level, logger, message), for log shippers."""

    def format(self, record: logging.LogRecord) -> str:
        out = {
            "time": self.formatTime(record, "%Y-%m-%dT%H:%M:%S%z"),
            "level": record.levelname,
            "logger": record.name,
            "message": record.getMessage(),
        }
        if record.exc_info:
            out["exception"] = record.exc_text or self.formatException(record.exc_info)
        return json.dumps(out)


#: Loggers of this project; every other logger belongs to a library (httpx, alembic, paho, uvicorn…).
OWN_LOGGERS = ("mtrr", "mtrr_kg")


class LibraryFilter(logging.Filter):
    """Let our own records through at the root level, and a library's only from ``library_level``:
    a client library logs a line per HTTP request or migration step at INFO, which would drown the
    manager's own events (one remote graph store: 720 of 732 lines in 40 s were httpx's)."""

    def __init__(self, own_level: int, library_level: int) -> None:
        super().__init__()
        self.own_level = own_level
        self.library_level = library_level

    def filter(self, record: logging.LogRecord) -> bool:
        own = record.name in OWN_LOGGERS or record.name.startswith(tuple(f"{n}." for n in OWN_LOGGERS))
        return record.levelno >= (self.own_level if own else self.library_level)


def setup_logging(fmt: str, level: str, library_level: str = "warning") -> None:
    """Log to stderr as text or JSON lines: ours from ``level``, libraries' from ``library_level``
    (everything from ``debug`` when ``level`` is ``debug``)."""
    handler = logging.StreamHandler(sys.stderr)
    handler.addFilter(redaction.RedactingFilter())  # no password of a URL in any line (docs/operations.md)
    handler.setFormatter(
        JsonFormatter()
        if fmt == "json"
        else logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    )
    own = logging.getLevelNamesMapping()[level.upper()]
    libraries = logging.getLevelNamesMapping()[library_level.upper()]
    handler.addFilter(LibraryFilter(own, own if own == logging.DEBUG else libraries))
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(min(own, libraries))


_LEVELS = ["debug", "info", "warning", "error", "critical"]


@click.command("serve")
@broker_options
@store_options
@click.option(
    "--mode",
    type=click.Choice(["task", "full"]),
    default="task",
    show_default=True,
    help="Default assignment mode for started missions.",
)
@click.option(
    "--client-id",
    default="mtrr-manager",
    show_default=True,
    envvar="MTRR_CLIENT_ID",
    help="MQTT client id; keep it stable so the broker session survives restarts [MTRR_CLIENT_ID].",
)
@click.option("--batch-size", default=500, show_default=True, help="Graph writer: entries per batch.")
@click.option(
    "--flush-interval", default=0.2, show_default=True, help="Graph writer: seconds before a partial batch."
)
@click.option(
    "--intake-batch",
    default=200,
    show_default=True,
    help="State vectors group-committed together (1 = one commit each); a QoS 1 vector is acknowledged "
    "once its group is committed (at most 50 ms later).",
)
@click.option(
    "--state-qos",
    type=click.Choice(["0", "1"]),
    default="1",
    show_default=True,
    help="QoS of state vectors. With 1, a vector is acknowledged only once committed (group commit); "
    "with 0 it is taken on receipt and lost if the manager dies before its commit.",
)
@click.option(
    "--check-availability/--no-check-availability",
    default=True,
    envvar="MTRR_CHECK_AVAILABILITY",
    show_default=True,
    help="Before a start, check that every assigned vehicle was heard from within --freshness, and ask "
    "the others for a fresh state (docs/fleet.md).",
)
@click.option(
    "--freshness", default=60.0, show_default=True, help="Seconds within which a vehicle counts as available."
)
@click.option(
    "--refresh-timeout",
    default=5.0,
    show_default=True,
    help="Seconds to wait for a REPORT_STATE answer before a vehicle is unreachable.",
)
@click.option(
    "--unavailable",
    type=click.Choice(["refuse", "drop"]),
    default="refuse",
    show_default=True,
    help="A vehicle still unavailable at start: refuse the mission, or drop the vehicle from it.",
)
@click.option(
    "--max-message-bytes",
    type=click.IntRange(min=1),
    default=limits.DEFAULT_MAX_MESSAGE_BYTES,
    show_default=True,
    envvar="MTRR_MAX_MESSAGE_BYTES",
    help="Largest vehicle report accepted; larger ones are refused [MTRR_MAX_MESSAGE_BYTES].",
)
@click.option(
    "--max-plan-bytes",
    type=click.IntRange(min=1),
    default=limits.DEFAULT_MAX_PLAN_BYTES,
    show_default=True,
    envvar="MTRR_MAX_PLAN_BYTES",
    help="Largest plan (+ fleet) Turtle text a start accepts [MTRR_MAX_PLAN_BYTES].",
)
@click.option(
    "--max-plan-triples",
    type=click.IntRange(min=1),
    default=limits.DEFAULT_MAX_PLAN_TRIPLES,
    show_default=True,
    envvar="MTRR_MAX_PLAN_TRIPLES",
    help="Most triples a start's plan (or fleet) may hold; parsing stops there [MTRR_MAX_PLAN_TRIPLES].",
)
@click.option(
    "--max-list-items",
    type=click.IntRange(min=1),
    default=limits.DEFAULT_MAX_LIST_ITEMS,
    show_default=True,
    envvar="MTRR_MAX_LIST_ITEMS",
    help="Longest RDF list a plan may hold [MTRR_MAX_LIST_ITEMS].",
)
@click.option(
    "--max-plan-actions",
    type=click.IntRange(min=1),
    default=limits.DEFAULT_MAX_PLAN_ACTIONS,
    show_default=True,
    envvar="MTRR_MAX_PLAN_ACTIONS",
    help="Most actions in one plan [MTRR_MAX_PLAN_ACTIONS].",
)
@click.option(
    "--max-report-rate",
    type=click.FloatRange(min=0),
    default=limits.DEFAULT_MAX_REPORT_RATE,
    show_default=True,
    envvar="MTRR_MAX_REPORT_RATE",
    help="Reports per second per vehicle, sustained (0: no limit) [MTRR_MAX_REPORT_RATE].",
)
@click.option(
    "--report-burst",
    type=click.IntRange(min=1),
    default=limits.DEFAULT_REPORT_BURST,
    show_default=True,
    envvar="MTRR_REPORT_BURST",
    help="Reports a vehicle may send at once above the rate [MTRR_REPORT_BURST].",
)
@click.option(
    "--clock-tolerance",
    type=click.FloatRange(min=0),
    default=DEFAULT_FUTURE_TOLERANCE,
    show_default=True,
    envvar="MTRR_CLOCK_TOLERANCE",
    help="Seconds a report's time may lie ahead of this manager's clock; beyond, it is flagged "
    "(clock_skew) and a state vector is refused [MTRR_CLOCK_TOLERANCE].",
)
@click.option(
    "--adaptation",
    type=click.Choice(["notify", "auto", "off"]),
    default="notify",
    show_default=True,
    envvar="MTRR_ADAPTATION",
    help="Work of a vehicle that fails or loses contact: propose a capable vehicle to the operator, "
    "reassign it at once, or leave it (docs/adaptation.md) [MTRR_ADAPTATION].",
)
@click.option(
    "--http",
    "http",
    default="127.0.0.1:8080",
    show_default=True,
    envvar="MTRR_HTTP",
    help="Address of the HTTP server (SPARQL endpoint, operator console); port 0 picks a free one "
    "[MTRR_HTTP].",
)
@click.option("--no-http", is_flag=True, help="Do not start the HTTP server.")
@click.option(
    "--operator-token-file",
    type=click.Path(dir_okay=False),
    default=None,
    help="File of NAME:TOKEN lines: the operators allowed to command over HTTP (else MTRR_OPERATOR_TOKENS).",
)
@click.option(
    "--accept-unregistered/--refuse-unregistered",
    default=False,
    show_default=True,
    envvar="MTRR_ACCEPT_UNREGISTERED",
    help="Reports from codenames not in the fleet registry: accept them (the first report announces the "
    "vehicle, known until restart) or refuse them, counted, one notification per burst "
    "[MTRR_ACCEPT_UNREGISTERED].",
)
@click.option(
    "--tiles",
    default=None,
    envvar="MTRR_TILES",
    metavar="URL",
    help="Tile server for the console's map, e.g. https://tiles.example/{z}/{x}/{y}.png; without it the "
    "map draws areas and tracks on a plain background and the page needs nothing beyond the station "
    "[MTRR_TILES].",
)
@click.option(
    "--sparql-timeout",
    type=click.FloatRange(min=0.1),
    default=30.0,
    show_default=True,
    envvar="MTRR_SPARQL_TIMEOUT",
    help="Seconds a query on the SPARQL endpoint may run before it is refused (503) [MTRR_SPARQL_TIMEOUT].",
)
@click.option(
    "--sparql-max-rows",
    type=click.IntRange(min=1),
    default=100_000,
    show_default=True,
    envvar="MTRR_SPARQL_MAX_ROWS",
    help="Most solutions (or triples) one endpoint answer may hold; larger answers are refused, never "
    "cut short [MTRR_SPARQL_MAX_ROWS].",
)
@click.option(
    "--sparql-admission/--no-sparql-admission",
    default=True,
    show_default=True,
    envvar="MTRR_SPARQL_ADMISSION",
    help="Hold the endpoint's queries back while the intake is busy (reports above --sparql-busy-rate, "
    "the history writing --sparql-busy-duty of the time, or the graph writer two batches behind), "
    "so that analysts cannot slow the vehicles' reports down; "
    "a query that waits longer than --sparql-timeout is refused (503, Retry-After) "
    "[MTRR_SPARQL_ADMISSION].",
)
@click.option(
    "--sparql-busy-queries",
    type=click.IntRange(min=1),
    default=DEFAULT_BUSY_RUNNING,
    show_default=True,
    envvar="MTRR_SPARQL_BUSY_QUERIES",
    help="Endpoint queries evaluating at once while the intake is busy (4 when it is idle) "
    "[MTRR_SPARQL_BUSY_QUERIES].",
)
@click.option(
    "--sparql-busy-cpu",
    type=click.FloatRange(min=0.001),
    default=DEFAULT_BUSY_CPU,
    show_default=True,
    envvar="MTRR_SPARQL_BUSY_CPU",
    help="CPU seconds per second the endpoint's queries may use while the intake is busy (no limit when "
    "it is idle) [MTRR_SPARQL_BUSY_CPU].",
)
@click.option(
    "--sparql-busy-rate",
    type=click.FloatRange(min=1.0),
    default=DEFAULT_BUSY_RATE,
    show_default=True,
    envvar="MTRR_SPARQL_BUSY_RATE",
    help="Reports per second (history journal entries) from which the intake counts as busy, as it does "
    "while the graph writer is two batches behind; set it above the fleet's steady rate "
    "[MTRR_SPARQL_BUSY_RATE].",
)
@click.option(
    "--sparql-busy-duty",
    type=click.FloatRange(min=0.01, max=1.0),
    default=DEFAULT_BUSY_DUTY,
    show_default=True,
    envvar="MTRR_SPARQL_BUSY_DUTY",
    help="Share of the time (0.01-1) with a history write open, over the last 0.5 s, from which the "
    "intake counts as busy, however many reports per second it reaches: an intake committing back to "
    "back, or slowed down by the queries themselves [MTRR_SPARQL_BUSY_DUTY].",
)
@click.option(
    "--sparql-update",
    is_flag=True,
    help="Accept SPARQL Update on the endpoint, from requests carrying an operator token.",
)
@click.option(
    "--log-format",
    type=click.Choice(["text", "json"]),
    default="text",
    show_default=True,
    help="text lines, or one JSON object per line (for log shippers).",
)
@click.option(
    "--log-level",
    type=click.Choice(_LEVELS, case_sensitive=False),
    default="info",
    show_default=True,
    help="Level of the manager's own log (mission starts, refusals, aborts, stores, broker).",
)
@click.option(
    "--library-log-level",
    type=click.Choice(_LEVELS, case_sensitive=False),
    default="warning",
    show_default=True,
    help="Level of the client libraries' logs (httpx requests, alembic, paho); debug with --log-level debug.",
)
@handle_errors
def command(
    broker: str,
    username: str | None,
    data: str | None,
    graph_url: str | None,
    history_url: str | None,
    mode: str,
    client_id: str,
    batch_size: int,
    flush_interval: float,
    intake_batch: int,
    state_qos: str,
    check_availability: bool,
    freshness: float,
    refresh_timeout: float,
    unavailable: str,
    log_format: str,
    max_message_bytes: int,
    max_plan_bytes: int,
    max_plan_triples: int,
    max_list_items: int,
    max_plan_actions: int,
    max_report_rate: float,
    report_burst: int,
    clock_tolerance: float,
    adaptation: str,
    http: str,
    no_http: bool,
    operator_token_file: str | None,
    accept_unregistered: bool,
    tiles: str | None,
    sparql_timeout: float,
    sparql_max_rows: int,
    sparql_update: bool,
    sparql_admission: bool,
    sparql_busy_queries: int,
    sparql_busy_cpu: float,
    sparql_busy_rate: float,
    sparql_busy_duty: float,
    log_level: str,
    library_log_level: str,
) -> None:
    """Run the mission manager: vehicles and operator talk to it over the broker.

    Restores the active missions found in the stores, then serves until SIGTERM or SIGINT, on which
    it flushes the graph writer and exits cleanly.
    """
    from mtrr_kg.registry import AvailabilityPolicy
    from mtrr_kg.station import Station
    from mtrr_kg.transport.mqtt import MqttTransport

    # Checked before connecting: a bad window is a clear error, not a half-started server.
    policy = AvailabilityPolicy(
        freshness, refresh_timeout, on_unavailable="drop" if unavailable == "drop" else "refuse"
    )
    web_settings = None
    if not no_http:
        from mtrr_kg.web.access import OperatorTokens
        from mtrr_kg.web.server import WebSettings, parse_address

        host, port = parse_address(http)
        web_settings = WebSettings(host, port, OperatorTokens.load(operator_token_file))
        web_settings.check()
        if tiles:
            from mtrr_kg.web.console import OPT_TILES, check_tiles

            web_settings.options[OPT_TILES] = check_tiles(tiles)
        web_settings.options.update(
            sparql_timeout=sparql_timeout,
            sparql_max_rows=sparql_max_rows,
            sparql_update=sparql_update,
            sparql_admission=sparql_admission,
            sparql_busy_queries=sparql_busy_queries,
            sparql_busy_cpu=sparql_busy_cpu,
            sparql_busy_rate=sparql_busy_rate,
            sparql_busy_duty=sparql_busy_duty,
        )
        if sparql_update and not web_settings.tokens:
            raise InputError(
                "--sparql-update needs operator tokens: updates are accepted only from a named operator",
                hint="give --operator-token-file FILE or MTRR_OPERATOR_TOKENS",
            )
    setup_logging(log_format, log_level, library_log_level)
    log = logging.getLogger("mtrr.serve")
    stop = threading.Event()

    def on_signal(signum: int, frame: FrameType | None) -> None:
        log.info("signal %s: stopping", signal.Signals(signum).name)
        stop.set()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    # Acknowledge each QoS 1 message only once its handler committed it to history.
    transport = MqttTransport(
        BrokerSettings.from_env(broker, username),
        client_id=client_id,
        clean_start=False,
        # --state-qos 1: vectors are subscribed at QoS 1, so the broker queues them for the session
        # while the manager is down (publish and subscribe apply it to every .../state topic).
        state_qos=int(state_qos),
        ack_after_handler=True,
    )
    # In force from the first message too: built before the open, passed to it.
    station_limits = limits.Limits(
        max_message_bytes,
        max_plan_bytes,
        max_report_rate,
        report_burst,
        max_plan_triples=max_plan_triples,
        max_list_items=max_list_items,
        max_plan_actions=max_plan_actions,
    )
    transport.connect()
    try:
        station = Station.open(
            transport,
            data=data,
            graph_url=graph_url,
            history_url=history_url,
            mode="full" if mode == "full" else "task",
            batch_size=batch_size,
            max_delay=flush_interval,
            availability=policy if check_availability else None,
            adaptation="auto" if adaptation == "auto" else "off" if adaptation == "off" else "notify",
            # A held QoS 1 vector's acknowledgement waits for its group commit (defer_ack), which the
            # loop below makes every 50 ms. In force from the first message (a resumed session
            # delivers during the open).
            intake_batch=max(1, intake_batch),
            propagate_store_errors=True,
            accept_unregistered=accept_unregistered,
            limits=station_limits,
            future_stamps=FutureStamps(clock_tolerance),
        )
    except Exception:
        transport.close()
        raise
    # Each mission start, refusal, pause, abort and end at INFO (restores happened during the open).
    station.manager.observe(mission_logger(logging.getLogger("mtrr.missions")))
    web = None
    if web_settings is not None:
        from mtrr_kg import config
        from mtrr_kg.web.server import URL_FILE, WebContext, WebServer, create_app

        try:
            web = WebServer(
                create_app(WebContext(station, web_settings)), web_settings.host, web_settings.port
            )
        except Exception:
            station.close()
            transport.close()
            raise
        web.start(config.data_dir(data) / URL_FILE)
        log.info("HTTP server on %s", web.url)
        click.echo(f"mtrr serve: HTTP on {web.url} (operator console: {web.url}/console/)", err=True)
    shown = redaction.url(broker)
    log.info("serving on %s (restored: %s)", shown, ", ".join(station.restored) or "none")
    click.echo(f"mtrr serve: ready on {shown}", err=True)
    try:
        ticks = 0
        while not stop.wait(0.05):
            ticks += 1
            # Held vectors, availability, pending starts; once a second timings and event rules over
            # the graph as the writer left it. A store error is logged and retried, never fatal.
            station.step(ticks)
    finally:
        t0 = time.perf_counter()
        if web is not None:
            web.stop()
        station.close()
        transport.close()
        log.info("stopped cleanly (final flush %.1f ms)", (time.perf_counter() - t0) * 1000)
