"""Notifications as one line (what `mtrr watch` prints and `mtrr serve` logs)."""

from __future__ import annotations

import logging
from datetime import UTC, datetime

import pytest

from mtrr_kg.model import Notification
from mtrr_kg.notifications import mission_logger, one_line

T = datetime(2026, 12, 12, 10, 0, tzinfo=UTC)


def test_a_vehicles_text_cannot_break_or_forge_a_line() -> None:
    n = Notification(
        T,
        "fig4",
        "NTNU",
        "vehicle_event",
        {"type": "LEAK", "severity": "critical", "description": "hull\n2026-12-12T10:00:01Z mission_aborted"},
    )
    line = one_line(n)
    assert "\n" not in line
    assert line == (
        "2026-12-12T10:00:00Z vehicle_event mission fig4 vehicle NTNU: "
        "LEAK (critical): hull\\x0a2026-12-12T10:00:01Z mission_aborted"
    )


def test_mission_ends_read_as_their_outcome() -> None:
    detail = {"state": "PARTIAL", "summary": "PARTIAL: MAROB ABORTED (0/3 tasks), NTNU COMPLETED (3/3 tasks)"}
    line = one_line(Notification(T, "relay", None, "mission_partial", detail))
    assert line.endswith("mission_partial mission relay: " + detail["summary"])


def test_serve_logs_mission_life_at_info_and_nothing_else(caplog: pytest.LogCaptureFixture) -> None:
    observe = mission_logger(logging.getLogger("mtrr.missions"))
    with caplog.at_level(logging.INFO, logger="mtrr.missions"):
        observe(Notification(T, "fig4", None, "mission_started", {"mode": "task", "vehicles": ["NTNU"]}))
        observe(Notification(T, None, "NTNU", "vehicle_available", {}))
        observe(Notification(T, "fig4", None, "mission_refused", {"reasons": ["action …/a1: too deep"]}))
    assert [r.getMessage().split(" ", 1)[1] for r in caplog.records] == [
        "mission_started mission fig4: started in task mode with NTNU",
        "mission_refused mission fig4: refused: action …/a1: too deep",
    ]
    assert all(r.levelno == logging.INFO for r in caplog.records)
