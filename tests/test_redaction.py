"""Passwords are masked wherever a URL is printed (issue 14, item 16): the station's log line, broker
and store URL errors, the CLI's error line and every log record of `mtrr serve`."""

from __future__ import annotations

import logging
import os
import uuid
from collections.abc import Iterator

import pytest
import sqlalchemy as sa
from click.testing import CliRunner

from mtrr_kg import redaction
from mtrr_kg.cli import main
from mtrr_kg.errors import ConfigError
from mtrr_kg.station import Station
from mtrr_kg.store.graph import parse_graph_url
from mtrr_kg.transport.inprocess import InProcessBus
from mtrr_kg.transport.mqtt import parse_broker_url
from tests.conftest import unavailable

SECRET = "S3cr-et.pw"


@pytest.mark.parametrize(
    ("given", "shown"),
    [
        (
            f"postgresql+psycopg://postgres:{SECRET}@db:5432/mtrr",
            "postgresql+psycopg://postgres:***@db:5432/mtrr",
        ),
        (f"mysql+pymysql://root:{SECRET}@127.0.0.1/test", "mysql+pymysql://root:***@127.0.0.1/test"),
        ("mqtt://op:p@ss:w@rd@broker:1883", "mqtt://op:***@broker:1883"),
        (
            f"history sqlite:///x and graph sparql+http://u:{SECRET}@h/q?x=1",
            "history sqlite:///x and graph sparql+http://u:***@h/q?x=1",
        ),
        ("mqtt://broker:1883 and user@example.org", "mqtt://broker:1883 and user@example.org"),
        ("postgresql://postgres@db/mtrr", "postgresql://postgres@db/mtrr"),
    ],
)
def test_text_masks_the_password_of_every_url(given: str, shown: str) -> None:
    assert redaction.text(given) == shown


def test_a_refused_broker_url_does_not_repeat_its_password() -> None:
    with pytest.raises(ConfigError) as err:
        parse_broker_url(f"mqtt://operator:{SECRET}@127.0.0.1:1883")
    assert SECRET not in str(err.value) and "***" in str(err.value)


def test_a_refused_graph_url_does_not_repeat_its_password() -> None:
    with pytest.raises(ConfigError) as err:
        parse_graph_url(f"sparql+http://u:{SECRET}@127.0.0.1:notaport/sparql")
    assert SECRET not in str(err.value)


def test_serve_with_credentials_in_the_broker_url_prints_no_password() -> None:
    result = CliRunner().invoke(
        main, ["serve", "--no-http", "--broker", f"mqtt://operator:{SECRET}@127.0.0.1:1"]
    )
    assert result.exit_code != 0
    assert "credentials do not belong in the URL" in result.output
    assert SECRET not in result.output


def test_the_serve_log_filter_masks_messages_arguments_and_tracebacks() -> None:
    record = logging.LogRecord(
        "x", logging.ERROR, __file__, 1, "open %s", (f"mysql://r:{SECRET}@h/db",), None
    )
    try:
        raise RuntimeError(f"cannot reach postgresql://p:{SECRET}@h/db")
    except RuntimeError:
        import sys

        record.exc_info = sys.exc_info()
    assert redaction.RedactingFilter().filter(record)
    line = logging.Formatter().format(record)
    assert SECRET not in line and "mysql://r:***@h/db" in line and "postgresql://p:***@h/db" in line


@pytest.fixture
def postgres_with_password() -> Iterator[str]:
    """A fresh PostgreSQL database, its URL carrying a password (the test server trusts loopback)."""
    admin_url = os.environ.get("MTRR_TEST_POSTGRES_URL")
    if not admin_url:
        unavailable("MTRR_TEST_POSTGRES_URL is not set")
    name = "mtrr_test_" + uuid.uuid4().hex[:12]
    admin = sa.create_engine(admin_url, isolation_level="AUTOCOMMIT")
    try:
        with admin.connect() as conn:
            conn.exec_driver_sql(f"CREATE DATABASE {name}")  # our hex name, never user input
    except sa.exc.OperationalError as exc:
        admin.dispose()
        unavailable(f"PostgreSQL cannot be reached: {exc.orig}")
    url = sa.engine.make_url(admin_url).set(database=name, password=SECRET)
    try:
        yield url.render_as_string(hide_password=False)
    finally:
        with admin.connect() as conn:
            conn.exec_driver_sql(f"DROP DATABASE {name} WITH (FORCE)")
        admin.dispose()


def test_the_station_open_line_masks_the_history_password(
    postgres_with_password: str, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    station = Station.open(
        InProcessBus(), graph_url="memory:", history_url=postgres_with_password, threaded_writer=False
    )
    station.close()
    opened = [r.getMessage() for r in caplog.records if "station open" in r.getMessage()]
    assert opened and "postgres:***@" in opened[0]
    assert SECRET not in caplog.text


def test_kg_stats_prints_the_history_url_without_its_password(postgres_with_password: str) -> None:
    result = CliRunner().invoke(
        main, ["kg", "stats", "--graph", "memory:", "--history", postgres_with_password]
    )
    assert result.exit_code == 0, result.output
    shown = "".join(result.output.split())  # the table title may wrap
    assert "postgres:***@" in shown and SECRET not in shown
