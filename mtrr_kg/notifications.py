"""Notifications to the operator as one line of text: what ``mtrr watch`` prints and what
``mtrr serve`` logs of each mission's life.

:func:`one_line` renders any :class:`~mtrr_kg.model.Notification` as a single line (time, kind,
mission, vehicle, then what happened, per kind); text that came from vehicles or plans is escaped so
that it can never break the line (no newlines, no control characters) nor forge another one.
:func:`mission_logger` is a notification sink for :meth:`MissionManager.observe
<mtrr_kg.mission.front.MissionManager.observe>` that logs each mission start, refusal, wait, pause,
resume, abort, restore and end at INFO.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Mapping
from typing import Any

from mtrr_kg.model import Notification
from mtrr_kg.protocol import format_time

__all__ = ["MISSION_LIFECYCLE", "mission_logger", "one_line"]

#: The notification kinds of a mission's life (logged by ``mtrr serve`` at INFO).
MISSION_LIFECYCLE = frozenset(
    {
        "mission_started",
        "mission_refused",
        "mission_waiting",
        "mission_paused",
        "mission_resumed",
        "mission_restored",
        "mission_aborted",
        "mission_completed",
        "mission_partial",
        "mission_failed",
    }
)

_MAX_TEXT = 500  # characters of one free-text field in a line
_CONTROL = {c: f"\\x{c:02x}" for c in (*range(0x00, 0x20), 0x7F)}


def _clean(value: object) -> str:
    """``value`` as text on one line: control characters escaped, long text cut with an ellipsis."""
    text = str(value).translate(_CONTROL)
    return text if len(text) <= _MAX_TEXT else text[: _MAX_TEXT - 1] + "…"


def _list(values: object) -> str:
    return ", ".join(_clean(v) for v in values) if isinstance(values, list) else _clean(values)


def _what(kind: str, d: Mapping[str, Any]) -> str:
    """What happened, per kind; the detail as compact JSON for kinds without a wording."""
    text = _mission_what(kind, d) if kind.startswith("mission_") else _report_what(kind, d)
    if text is not None:
        return text
    if "reason" in d and isinstance(d["reason"], str):
        return _clean(d["reason"])
    return _clean(json.dumps(d, ensure_ascii=False, sort_keys=True, default=str)) if d else ""


def _mission_what(kind: str, d: Mapping[str, Any]) -> str | None:
    """The wording of a mission's life (None: none for this kind)."""
    if kind == "mission_started":
        return f"started in {_clean(d.get('mode'))} mode with {_list(d.get('vehicles', []))}"
    if kind == "mission_refused":
        return "refused: " + "; ".join(_clean(r) for r in d.get("reasons", []))
    if kind == "mission_waiting":
        return f"waits for a fresh state from {_list(d.get('vehicles', []))}"
    if kind in ("mission_completed", "mission_partial", "mission_failed"):
        return _clean(d.get("summary", ""))
    if kind == "mission_aborted":
        return f"aborted ({_clean(d.get('reason', 'operator'))})" + (
            f"; {_clean(d['summary'])}" if "summary" in d else ""
        )
    return None


def _report_what(kind: str, d: Mapping[str, Any]) -> str | None:
    """The wording of an event, a task or a plan change (None: none for this kind)."""
    if kind in ("event_inferred", "event_cleared"):
        text = f"{_clean(d.get('class'))} ({_clean(d.get('severity'))}): {_clean(d.get('description'))}"
        return text + (f" [{_clean(d['reason'])}]" if kind == "event_cleared" and "reason" in d else "")
    if kind == "vehicle_event":
        return f"{_clean(d.get('type'))} ({_clean(d.get('severity'))}): {_clean(d.get('description'))}"
    if kind in ("task_failed", "task_aborted", "task_waiting"):
        text = f"task {_clean(d.get('task'))}"
        return text + (f" waits for {_list(d['depends_on'])}" if "depends_on" in d else "")
    if kind == "vehicle_plan_finished":
        return f"plan {_clean(d.get('outcome'))}" + (f" ({_clean(d['reason'])})" if "reason" in d else "")
    if kind == "reassignment_proposed":
        return f"{_clean(d.get('reason'))}; accept: {_clean(d.get('accept'))}"
    if kind == "reassigned":
        labels = d.get("labels", {})
        copies = [f"{_clean(c)} ({_clean(labels.get(c, ''))})" for c in d.get("copies", {}).values()]
        return f"change {_clean(d.get('number'))} to {_clean(d.get('to'))}: " + ", ".join(copies)
    return None


def one_line(n: Notification) -> str:
    """``TIME KIND [mission M] [vehicle V]: what happened`` on one line."""
    head = f"{format_time(n.time)} {n.kind}"
    if n.mission is not None:
        head += f" mission {_clean(n.mission)}"
    if n.vehicle is not None:
        head += f" vehicle {_clean(n.vehicle)}"
    what = _what(n.kind, n.detail)
    return f"{head}: {what}" if what else head


def mission_logger(logger: logging.Logger) -> Callable[[Notification], None]:
    """An observer that logs the mission-life notifications (:data:`MISSION_LIFECYCLE`) at INFO."""

    def observe(n: Notification) -> None:
        if n.kind in MISSION_LIFECYCLE:
            logger.info("%s", one_line(n))

    return observe
