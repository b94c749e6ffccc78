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

from mtrr_kg import limits
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.options import broker_options, store_options
from mtrr_kg.config import BrokerSettings
from mtrr_kg.errors import InputError, MtrrError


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
            out["exception"] = self.formatException(record.exc_info)
        return json.dumps(out)


def setup_logging(fmt: str, level: str) -> None:
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(
        JsonFormatter()
        if fmt == "json"
        else logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    )
    root = logging.getLogger()
    root.handlers[:] = [handler]
    root.setLevel(level.upper())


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
    help="State vectors group-committed together (1 = one commit each; forced to 1 with --state-qos 1).",
)
@click.option(
    "--state-qos",
    type=click.Choice(["0", "1"]),
    default="0",
    show_default=True,
    help="QoS of state vectors. With 1, each vector is acknowledged only once committed.",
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
    "--sparql-update",
    is_flag=True,
    help="Accept SPARQL Update on the endpoint, from requests carrying an operator token.",
)
@click.option("--log-format", type=click.Choice(["text", "json"]), default="text", show_default=True)
@click.option("--log-level", default="info", show_default=True)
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
    max_report_rate: float,
    report_burst: int,
    adaptation: str,
    http: str,
    no_http: bool,
    operator_token_file: str | None,
    sparql_timeout: float,
    sparql_max_rows: int,
    sparql_update: bool,
    log_level: str,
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
        web_settings.options.update(
            sparql_timeout=sparql_timeout, sparql_max_rows=sparql_max_rows, sparql_update=sparql_update
        )
        if sparql_update and not web_settings.tokens:
            raise InputError(
                "--sparql-update needs operator tokens: updates are accepted only from a named operator",
                hint="give --operator-token-file FILE or MTRR_OPERATOR_TOKENS",
            )
    setup_logging(log_format, log_level)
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
        ack_after_handler=True,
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
            # A QoS 1 vector is acknowledged when its handler returns, so it must be committed by then.
            # Both are in force from the first message (a resumed session delivers during the open).
            intake_batch=1 if state_qos == "1" else max(1, intake_batch),
            propagate_store_errors=True,
        )
    except Exception:
        transport.close()
        raise
    station.manager.set_limits(
        limits.Limits(max_message_bytes, max_plan_bytes, max_report_rate, report_burst)
    )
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
        click.echo(f"mtrr serve: HTTP on {web.url}", err=True)
    log.info("serving on %s (restored: %s)", broker, ", ".join(station.restored) or "none")
    click.echo(f"mtrr serve: ready on {broker}", err=True)
    try:
        ticks = 0
        while not stop.wait(0.05):
            station.manager.flush_intake()
            station.manager.tick()  # availability changes, pending starts past their timeout
            ticks += 1
            if ticks % 20 == 0:
                station.manager.persist_timings()
                # Event rules once a second over the graph as the writer thread left it (at most
                # --flush-interval behind); a graph outage is logged and retried next second.
                try:
                    station.manager.infer(flush=False)
                except MtrrError as exc:
                    log.error("event rules failed: %s", exc)
    finally:
        t0 = time.perf_counter()
        if web is not None:
            web.stop()
        station.close()
        transport.close()
        log.info("stopped cleanly (final flush %.1f ms)", (time.perf_counter() - t0) * 1000)
