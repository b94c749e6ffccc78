"""What the manager does when a mission breaks after it was recorded: a start that fails once the
history holds the mission, and a mission that cannot be restored after a restart.

- **A start that fails after it was recorded** (its first dispatch cannot be encoded or sent, a bug
  in building its vehicles) is marked FAILED in history with the reason, its vehicles are released and
  told ABORT where a task had already gone out, and the start is refused with the reason. The mission
  never stays ACTIVE, so a restart does not meet it again.
- **A mission that cannot be restored** is skipped: whatever part of it was loaded is dropped, the
  operator gets a ``mission_restore_failed`` notification with the reason, and the other missions are
  restored. Its state in history is left as it was (the failure may be an outage that passes); it is
  tried again at the next restart.

Both take the manager's rooms as ``(book, ports)`` (mtrr_kg/mission/) and touch only the book's
missions and vehicle → mission map; they are called with the manager's lock held.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable
from typing import TYPE_CHECKING

from mtrr_kg import protocol
from mtrr_kg.errors import MtrrError
from mtrr_kg.model import MissionState, TaskState
from mtrr_kg.store.history import MissionRecord

if TYPE_CHECKING:
    from mtrr_kg.mission.ports import Ports
    from mtrr_kg.mission.state import Book

    Rooms = tuple[Book, Ports]

log = logging.getLogger(__name__)


def fail_recorded_start(rooms: Rooms, mission_id: str, error: BaseException) -> str:
    """Undo a start that failed after ``record_mission``: FAILED in history, vehicles released (an
    ABORT to each that was already sent a task). Returns the reason, for the refusal."""
    reason = f"the start failed after the mission was recorded, so it is marked FAILED: {error}"
    log.error("mission %r: %s", mission_id, reason)
    book, ports = rooms
    rt = book.missions.get(mission_id)
    sent = (
        []
        if rt is None
        else [
            vv.codename
            for vv in rt.vehicles.values()
            if vv.dispatched or any(s is TaskState.DISPATCHED for s in vv.states.values())
        ]
    )
    book.forget(mission_id)
    for codename in sent:
        try:
            ports.transport.publish(
                protocol.control_topic(codename), protocol.control_message(mission_id, "ABORT"), qos=1
            )
        except Exception as exc:  # best effort: the mission is failed either way
            log.error("mission %r: ABORT to %s not sent: %s", mission_id, codename, exc)
    try:
        ports.history.set_mission_state(mission_id, MissionState.FAILED, ports.clock(), reason)
    except MtrrError as exc:
        log.error("mission %r: could not be marked FAILED: %s", mission_id, exc)
    return reason


def restore_each(
    rooms: Rooms,
    records: Iterable[MissionRecord],
    restore_one: Callable[[MissionRecord], None],
) -> list[str]:
    """Restore each recorded mission with ``restore_one``; one that raises is skipped and notified
    (``mission_restore_failed``). Returns the ids restored."""
    book, ports = rooms
    restored: list[str] = []
    for rec in records:
        if rec.id in book.missions:
            continue
        try:
            restore_one(rec)
        except Exception as exc:  # any single mission, whatever broke, must not stop the others
            log.exception("mission %r not restored", rec.id)
            book.forget(rec.id)
            detail = {"reason": f"{type(exc).__name__}: {exc}"[:2000], "state": rec.state.value}
            try:
                ports.notify("mission_restore_failed", rec.id, None, detail)
            except MtrrError as notify_exc:
                log.error("mission %r: restore failure not notified: %s", rec.id, notify_exc)
            continue
        restored.append(rec.id)
    return restored
