"""Missions a manager knows only from its history: they ended before it started.

A manager restores the active missions from the stores and holds the ones it runs; a mission that
ended under an earlier run (or in ``mtrr demo`` on the same data folder) is only in the history. Its
id stays used (a start naming it is refused), so ``status`` and ``abort`` must also know it: status
shows its recorded state, and commands that would change it are refused saying it is over, never
"no mission".
"""

from __future__ import annotations

from typing import Any

from mtrr_kg.errors import MissionError
from mtrr_kg.model import TaskState
from mtrr_kg.protocol import format_time
from mtrr_kg.store.history import History
from mtrr_kg.store.history.records import MissionRecord


def recorded_summary(history: History, mission_id: str) -> dict[str, Any] | None:
    """The status summary of a mission recorded in ``history`` (None when it is not there), in the
    shape of a running mission's, plus ``recorded`` (true), ``ended`` (time) and ``reason``.

    Per vehicle: ``tasks`` counts the tasks sent to it and ``done`` those that completed (the plan
    is not parsed again); ``plan`` is ``-`` and ``current`` None, as nothing runs any more.
    """
    record = history.mission(mission_id)
    if record is None:
        return None
    states = history.task_states(mission_id)
    vehicles: dict[str, dict[str, Any]] = {
        codename: {"level": "-", "plan": "-", "current": None, "done": 0, "tasks": 0}
        for codename in record.vehicles.values()
    }
    seen: set[str] = set()
    for dispatch in history.dispatches(mission_id):
        codename = record.vehicles.get(dispatch.vehicle_iri)
        if codename is None or dispatch.task.task in seen:
            continue
        seen.add(dispatch.task.task)
        entry = vehicles[codename]
        entry["level"] = dispatch.task.level
        entry["tasks"] += 1
        entry["done"] += states.get(dispatch.task.task) is TaskState.COMPLETED
    return {
        "mission": record.id,
        "state": record.state.value,
        "mode": record.mode,
        "vehicles": vehicles,
        "recorded": True,
        "ended": format_time(record.updated),
        "reason": record.reason,
    }


def ended_error(record: MissionRecord) -> MissionError:
    """The refusal of a command that would change a mission that ended before this manager started."""
    if record.state.is_active:  # recorded as running, yet not restored: say so rather than "ended"
        return MissionError(
            f"mission {record.id!r} is recorded {record.state.value} but is not running in this manager"
        )
    return MissionError(
        f"mission {record.id!r} is {record.state.value}: it ended at {format_time(record.updated)}, "
        "before this manager started, and can no longer be changed"
    )
