"""``mtrr serve``'s log (issue 13 item 7): the manager's own events at INFO, client libraries (httpx's
line per request, alembic's migration steps, paho) at WARNING unless asked for."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import pytest

from mtrr_kg.cli.serve import setup_logging
from tests.mosquitto import Broker, mosquitto
from tests.test_serve import Serve

__all__ = ["mosquitto"]


@pytest.fixture
def restore_logging() -> Iterator[None]:
    root = logging.getLogger()
    handlers, level = root.handlers[:], root.level
    yield
    root.handlers[:] = handlers
    root.setLevel(level)


def _emit(capsys: pytest.CaptureFixture[str]) -> str:
    logging.getLogger("httpx").info("HTTP Request: POST http://127.0.0.1:7878/query 200 OK")
    logging.getLogger("alembic.runtime.migration").info("Context impl SQLiteImpl.")
    logging.getLogger("httpx").warning("retrying after a timeout")
    logging.getLogger("mtrr_kg.manager").info("mission trial started")
    logging.getLogger("mtrr.serve").debug("tick")
    return capsys.readouterr().err


@pytest.mark.usefixtures("restore_logging")
def test_libraries_at_warning_ours_at_info(capsys: pytest.CaptureFixture[str]) -> None:
    setup_logging("text", "info")
    err = _emit(capsys)
    assert "HTTP Request" not in err and "SQLiteImpl" not in err
    assert "retrying after a timeout" in err and "mission trial started" in err and "tick" not in err


@pytest.mark.usefixtures("restore_logging")
def test_debug_shows_everything_and_libraries_can_be_asked_for(capsys: pytest.CaptureFixture[str]) -> None:
    setup_logging("text", "debug")
    err = _emit(capsys)
    assert "HTTP Request" in err and "SQLiteImpl" in err and "tick" in err
    setup_logging("json", "info", "info")
    err = _emit(capsys)
    assert '"logger": "httpx"' in err and "tick" not in err


@pytest.mark.real
def test_serve_log_holds_our_events_not_library_chatter(mosquitto: Broker, tmp_path: Path) -> None:
    serve = Serve(mosquitto, tmp_path / "data", "--no-check-availability", "--http", "127.0.0.1:0")
    try:
        assert serve.stop() == 0
    finally:
        if serve.proc.poll() is None:
            serve.proc.kill()
    log = serve.log.read_text()
    assert "INFO mtrr_kg.station: station open" in log and "stopped cleanly" in log
    assert "alembic" not in log  # its INFO lines at every start (schema check) are not the manager's
