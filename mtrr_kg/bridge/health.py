"""What the vehicle says about its own health: HEARTBEAT.system_status and STATUSTEXT.

- :func:`status_failure`: a HEARTBEAT whose ``system_status`` is MAV_STATE_EMERGENCY or
  MAV_STATE_FLIGHT_TERMINATION ends the running task FAILED (the autopilot reports a failure);
  MAV_STATE_CRITICAL (a failsafe, the vehicle can still navigate) is a warning event only.
- :class:`StatusTexts`: STATUSTEXT of severity WARNING or worse becomes a vehicle event
  (``MAVLINK_STATUSTEXT``), EMERGENCY/ALERT/CRITICAL as ``critical``, ERROR/WARNING as ``warning``; the
  same text is forwarded at most once per ``repeat_after`` seconds, so a looping autopilot message
  does not flood the manager.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import common as mavlink2

Severity = Literal["info", "warning", "critical"]
_FAILED_STATES = {mavlink2.MAV_STATE_EMERGENCY, mavlink2.MAV_STATE_FLIGHT_TERMINATION}


def state_name(value: int) -> str:
    entry = mavlink2.enums["MAV_STATE"].get(value)
    return entry.name if entry is not None else f"MAV_STATE {value}"


def status_failure(system_status: int) -> tuple[Severity, str] | None:
    """(severity, text) when ``system_status`` is a failure (critical) or a failsafe (warning)."""
    if system_status in _FAILED_STATES:
        return "critical", f"HEARTBEAT system_status {state_name(system_status)}"
    if system_status == mavlink2.MAV_STATE_CRITICAL:
        return "warning", "HEARTBEAT system_status MAV_STATE_CRITICAL (failsafe)"
    return None


def _text_of(msg: Any) -> str:
    raw = msg.text
    text = raw.decode("utf-8", "replace") if isinstance(raw, bytes | bytearray) else str(raw)
    return text.rstrip("\x00").strip()


@dataclass
class StatusTexts:
    """Forwards a vehicle's warnings, each text at most once per ``repeat_after`` seconds."""

    repeat_after: float = 10.0
    _last: dict[str, float] = field(default_factory=dict)

    def event(self, msg: Any, now: float) -> tuple[Severity, str] | None:
        """(severity, text) of a STATUSTEXT to forward, or None."""
        if msg.severity > mavlink2.MAV_SEVERITY_WARNING:
            return None
        text = _text_of(msg)
        if not text:
            return None
        last = self._last.get(text)
        if last is not None and now - last < self.repeat_after:
            return None
        if len(self._last) > 1000:
            self._last.clear()
        self._last[text] = now
        severity: Severity = "critical" if msg.severity <= mavlink2.MAV_SEVERITY_CRITICAL else "warning"
        return severity, text
