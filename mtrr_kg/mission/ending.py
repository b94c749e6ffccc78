"""How a mission ends.

:func:`check_mission_end` ends a mission once every vehicle plan is over and nothing waits for the
operator, judging its outcome (mtrr_kg/outcome.py), rolling the plan's undispatched actions up
(:func:`roll_up`) and recording both. Every room that can finish a mission's last task calls it
(reports, events, control, proposals, start, restore), so it depends on none of them.
"""

from __future__ import annotations

import functools
import logging

from mtrr_kg.errors import StoreError
from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.mission.dispatch import done, mission_states, units
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book, MissionRuntime
from mtrr_kg.model import MissionState, TaskState
from mtrr_kg.outcome import MissionOutcome, VehicleOutcome, vehicle_outcome

log = logging.getLogger("mtrr_kg.manager")


def set_state(book: Book, ports: Ports, rt: MissionRuntime, state: MissionState, reason: str | None) -> None:
    """Record the mission's new state; one no longer active releases its vehicles."""
    ports.history.set_mission_state(rt.mission_id, state, ports.clock(), reason)
    rt.state = state
    if not state.is_active:
        for vv in rt.vehicles.values():
            book.release(vv)


def check_mission_end(book: Book, ports: Ports, rt: MissionRuntime) -> None:
    """End ``rt`` when every vehicle plan is over and no proposal waits for the operator."""
    if not rt.state.is_active or not all(vv.finished for vv in rt.vehicles.values()):
        return
    if rt.proposals:
        # Every vehicle is done; what is still proposed waits for the operator (policy notify):
        # `mtrr mission reassign` gives it to a vehicle, `--decline` lets the mission end.
        return
    # The final state says what happened (mtrr_kg/outcome.py): COMPLETED only when every
    # vehicle's work was done (a failed or aborted plan whose work its reassigned copies
    # completed counts as done), else PARTIAL, ABORTED or FAILED.
    outcome = judge(book, rt)
    roll_up(ports, rt)
    set_state(book, ports, rt, outcome.state, f"every vehicle plan is over; {outcome.summary()}")
    record_outcome(ports, rt, outcome)
    ports.notify(outcome.notification, rt.mission_id, None, outcome.detail())
    book.ended.append(rt.mission_id)


def judge(book: Book, rt: MissionRuntime, *, aborted: bool = False) -> MissionOutcome:
    """Each vehicle's outcome and the mission's final state (mtrr_kg/outcome.py)."""
    was_recovered = functools.partial(recovered, rt)
    vehicles = [vehicle_outcome(vv, functools.partial(was_recovered, vv)) for vv in rt.vehicles.values()]
    for iri in rt.mission.vehicles:
        if iri not in rt.vehicles:  # dropped at the start: unavailable (docs/fleet.md)
            codename = book.fleet[iri].codename if iri in book.fleet else iri
            vehicles.append(VehicleOutcome(codename, iri, "DROPPED"))
    return MissionOutcome.judge(rt.mission_id, vehicles, aborted=aborted)


def recovered(rt: MissionRuntime, vv: VirtualVehicle) -> bool:
    """Every action ``vv`` left undone was completed by a vehicle it was reassigned to."""
    states = mission_states(rt)
    return all(done(rt, high, states) for high, _ in units(rt, vv))


def record_outcome(ports: Ports, rt: MissionRuntime, outcome: MissionOutcome) -> None:
    """Keep the outcome (status) and put it in the mission graph; the history holds its summary
    already, so a graph that refuses is logged, not fatal."""
    rt.outcome = outcome
    try:
        ports.graph.add(outcome.quads(rt.mission.iri))
    except StoreError as exc:
        log.error("outcome of mission %r not in the graph: %s", rt.mission_id, exc)


def roll_up(ports: Ports, rt: MissionRuntime) -> None:
    """Give a final state to the plan's actions that were never dispatched: a high-level action
    decomposed for a legacy vehicle takes its children's outcome; the other level of a vehicle
    that plans onboard is SKIPPED (it was not its level)."""
    dispatched: dict[str, TaskState] = {}
    children: dict[str, list[TaskState]] = {}
    for vv in rt.vehicles.values():
        for task in vv.tasks:
            dispatched[task.task] = vv.states[task.task]
            parent = task.params.get("parent")
            if isinstance(parent, str):
                children.setdefault(parent, []).append(vv.states[task.task])
    now = ports.clock()
    with ports.history.batch() as b:
        for action in rt.mission.actions:
            if action.iri in dispatched:
                continue
            b.set_task_state(rt.mission_id, action.iri, _rolled_up(children.get(action.iri)), now)


def _rolled_up(kids: list[TaskState] | None) -> TaskState:
    if not kids:
        return TaskState.SKIPPED
    if all(k is TaskState.COMPLETED for k in kids):
        return TaskState.COMPLETED
    return next((k for k in kids if k in (TaskState.FAILED, TaskState.ABORTED)), TaskState.SKIPPED)
