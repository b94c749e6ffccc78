"""MAVLink commands (COMMAND_LONG → COMMAND_ACK) with the command protocol's timeouts and retries.

:class:`CommandExchange` is a pure state machine like :class:`~mtrr_kg.bridge.mission_upload.MissionUpload`:
it returns the messages to send and ends ``accepted`` (MAV_RESULT_ACCEPTED), ``failed`` (any other
MAV_RESULT, named in ``reason``) or ``failed`` after ``retries`` repeats without an answer. A repeat
carries ``confirmation`` + 1, as mavlink.io asks. MAV_RESULT_IN_PROGRESS keeps waiting.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from pymavlink.dialects.v20 import common as mavlink2

CommandState = Literal["idle", "waiting", "accepted", "failed"]


def command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"MAV_CMD {command}"


def result_name(value: int) -> str:
    entry = mavlink2.enums["MAV_RESULT"].get(value)
    return entry.name if entry is not None else f"MAV_RESULT {value}"


@dataclass
class CommandExchange:
    """One COMMAND_LONG ``command`` with ``params`` (up to 7) to the target, and its acknowledgement."""

    mav: mavlink2.MAVLink
    target_system: int
    target_component: int
    command: int
    params: tuple[float, ...] = ()
    timeout: float = 1.0
    retries: int = 3
    #: What the exchange is for (the bridge's bookkeeping: "start", "abort", "pause", "resume").
    purpose: str = ""
    #: The task it is for (the bridge's task key), so that a late answer is not taken for another's.
    subject: str = ""
    state: CommandState = "idle"
    reason: str | None = None
    _confirmation: int = 0
    _deadline: float = field(default=0.0, repr=False)

    @property
    def done(self) -> bool:
        return self.state in ("accepted", "failed")

    @property
    def name(self) -> str:
        return command_name(self.command)

    def start(self, now: float) -> list[Any]:
        if self.state != "idle":
            raise RuntimeError(f"command already {self.state}")
        self.state = "waiting"
        return self._send(now)

    def handle(self, msg: Any, now: float) -> list[Any]:
        """A COMMAND_ACK for this command ends (or prolongs) the exchange; anything else is ignored."""
        if self.state != "waiting" or msg.get_type() != "COMMAND_ACK" or msg.command != self.command:
            return []
        if msg.result == mavlink2.MAV_RESULT_ACCEPTED:
            self.state = "accepted"
        elif msg.result == mavlink2.MAV_RESULT_IN_PROGRESS:
            self._deadline = now + self.timeout
        else:
            self.state = "failed"
            self.reason = f"{self.name}: COMMAND_ACK {result_name(int(msg.result))} ({int(msg.result)})"
        return []

    def tick(self, now: float) -> list[Any]:
        if self.state != "waiting" or now < self._deadline:
            return []
        if self._confirmation >= self.retries:
            self.state = "failed"
            self.reason = (
                f"{self.name}: no COMMAND_ACK after {self.retries + 1} tries, {self.timeout:g} s each"
            )
            return []
        self._confirmation += 1
        return self._send(now)

    def _send(self, now: float) -> list[Any]:
        self._deadline = now + self.timeout
        p = [*self.params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0][:7]
        msg = self.mav.command_long_encode(
            self.target_system, self.target_component, self.command, self._confirmation, *p
        )
        return [msg]
