"""The operator's hand on a running mission.

:func:`abort` (one vehicle's plan or the whole mission), :func:`pause`, :func:`resume`,
:func:`status`. How a mission ends (also after an abort) is :mod:`mtrr_kg.mission.ending`.
"""

from __future__ import annotations

import logging
from typing import Any

from mtrr_kg import protocol, recorded
from mtrr_kg.errors import MissionError, UnknownMission, UnknownVehicle
from mtrr_kg.fleet import PlanState, VirtualVehicle
from mtrr_kg.mission import proposals
from mtrr_kg.mission.dispatch import dispatch
from mtrr_kg.mission.ending import check_mission_end, judge, record_outcome, set_state
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book, MissionRuntime
from mtrr_kg.model import MissionState, TaskState

log = logging.getLogger("mtrr_kg.manager")


def runtime(book: Book, ports: Ports, mission_id: str) -> MissionRuntime:
    """The running (or run) mission ``mission_id``; :class:`UnknownMission`, or the error saying it
    ended under an earlier run (mtrr_kg/recorded.py)."""
    rt = book.missions.get(mission_id)
    if rt is None:
        record = ports.history.mission(mission_id)
        if record is not None:  # ended under an earlier run: over, not unknown (mtrr_kg.recorded)
            raise recorded.ended_error(record)
        raise UnknownMission(f"no mission {mission_id!r} in this manager")
    return rt


def abort(book: Book, ports: Ports, mission_id: str, vehicle: str | None, reason: str) -> dict[str, Any]:
    """Abort one vehicle's plan (``vehicle`` = codename; the others go on) or the whole mission:
    ABORT on each vehicle's control topic, states recorded; later reports for the aborted tasks
    dispatch nothing. Raises :class:`UnknownMission` / :class:`MissionError`."""
    rt = runtime(book, ports, mission_id)
    if not rt.state.is_active:
        raise MissionError(f"mission {mission_id!r} is {rt.state.value}: nothing to abort")
    targets = _abort_targets(rt, vehicle)
    now = ports.clock()
    for vv in targets:
        _abort_plan(book, ports, rt, vv, now, reason)
    if vehicle is None:
        outcome = judge(book, rt, aborted=True)
        set_state(book, ports, rt, MissionState.ABORTED, f"{reason}; {outcome.summary()}")
        record_outcome(ports, rt, outcome)
        ports.notify("mission_aborted", mission_id, None, {"reason": reason, **outcome.detail()})
        ports.writer.notify()
    else:
        proposals.adapt(book, ports, rt)
        check_mission_end(book, ports, rt)
    return rt.summary()


def _abort_targets(rt: MissionRuntime, vehicle: str | None) -> list[VirtualVehicle]:
    if vehicle is None:
        return [vv for vv in rt.vehicles.values() if not vv.finished]
    vv = rt.by_codename(vehicle)
    if vv is None:
        raise UnknownVehicle(f"vehicle {vehicle} is not in mission {rt.mission_id!r}")
    if vv.finished:
        raise MissionError(f"the plan of {vehicle} in mission {rt.mission_id!r} is already {vv.plan_state}")
    return [vv]


def _abort_plan(
    book: Book, ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, now: Any, reason: str
) -> None:
    mission_id = rt.mission_id
    ports.transport.publish(
        protocol.control_topic(vv.codename), protocol.control_message(mission_id, "ABORT"), qos=1
    )
    cur = vv.current()
    rest = [t for t in vv.tasks[vv.cursor + 1 :] if not vv.states[t.task].is_final]
    vv.end(PlanState.ABORTED, TaskState.ABORTED)
    with ports.history.batch() as b:
        if cur is not None:
            b.set_task_state(mission_id, cur.task, TaskState.ABORTED, now)
        for t in rest:
            b.set_task_state(mission_id, t.task, TaskState.SKIPPED, now)
    book.release(vv)
    rt.proposals.pop(vv.vehicle.iri, None)
    # No proposal: the operator chose to stop this vehicle; `reassign` still moves its
    # remaining work when asked.
    ports.notify("vehicle_plan_aborted", mission_id, vv.codename, {"reason": reason})


def pause(book: Book, ports: Ports, mission_id: str) -> dict[str, Any]:
    """Stop dispatching: reports are still stored; completed tasks wait for ``resume``."""
    rt = runtime(book, ports, mission_id)
    if rt.state is not MissionState.ACTIVE:
        raise MissionError(f"mission {mission_id!r} is {rt.state.value}: only an active mission pauses")
    set_state(book, ports, rt, MissionState.PAUSED, "operator")
    ports.notify("mission_paused", mission_id, None, {})
    return rt.summary()


def resume(book: Book, ports: Ports, mission_id: str) -> dict[str, Any]:
    """Continue where the mission stopped: publish each vehicle's next task that waited."""
    rt = runtime(book, ports, mission_id)
    if rt.state is not MissionState.PAUSED:
        raise MissionError(f"mission {mission_id!r} is {rt.state.value}: only a paused mission resumes")
    set_state(book, ports, rt, MissionState.ACTIVE, "operator")
    if rt.mode == "task":
        dispatch(ports, rt, list(rt.vehicles.values()))
    ports.notify("mission_resumed", mission_id, None, {})
    return rt.summary()


def status(book: Book, ports: Ports, mission_id: str | None) -> list[dict[str, Any]]:
    """Summaries of one mission or of every mission this manager runs or ran since it started,
    each with its open proposals, waiting tasks and open events (mtrr_kg/mission_status.py); one
    that ended before this manager started is summarized from the history (mtrr_kg/recorded.py)."""
    from mtrr_kg.mission_status import mission_status

    if mission_id is not None and mission_id not in book.missions:
        summary = recorded.recorded_summary(ports.history, mission_id)
        if summary is not None:
            return [summary]
    runtimes = [runtime(book, ports, mission_id)] if mission_id is not None else list(book.missions.values())
    return [mission_status(rt, ports.inference.open_events(rt.mission_id)) for rt in runtimes]


def persist_timings(ports: Ports) -> None:
    """Write the accumulated per-report timings to history (aggregated rows)."""
    rows = ports.ledger.drain()
    if not rows:
        return
    now = ports.clock()
    with ports.history.batch() as b:
        for mission, activity, sub, total, count in rows:
            b.record_timing(mission, activity, sub, total, now, count=count)
