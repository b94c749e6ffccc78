"""Plan changes applied to a running mission: the operator's edits, and any change (edit or
reassignment, mtrr_kg/adaptation.py) validated, committed and dispatched.

A change is validated by the plan shapes over the plan after it (:func:`validate_change`), then
committed (:func:`commit_change`): the history first (the record a restart follows, and a ``plan``
entry of the graph journal in the same transaction), then the virtual vehicles (:func:`replan`);
the graph writer puts it in the mission graph, then what it released is dispatched.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

from rdflib import Graph

from mtrr_kg import vocab
from mtrr_kg.adaptation import PlanChange
from mtrr_kg.errors import MissionError, StoreError, UnknownVehicle
from mtrr_kg.fleet import PlanState, VirtualVehicle, build_virtual_vehicles
from mtrr_kg.mission.dispatch import dispatch
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book, MissionRuntime
from mtrr_kg.model import MissionState, TaskState
from mtrr_kg.start_check import input_size, read_plan_input
from mtrr_kg.validation import cross_vehicle_dependencies, validate_plan

log = logging.getLogger("mtrr_kg.manager")


def edit_plan(
    book: Book,
    ports: Ports,
    rt: MissionRuntime,
    vehicle: str,
    kind: str,
    *,
    action: str | None,
    after: str | None,
    actions: Graph | str | Path | None,
) -> dict[str, Any]:
    """Edit the plan of ``vehicle`` in the active mission ``rt`` (see :meth:`MissionManager.edit_plan
    <mtrr_kg.mission.front.MissionManager.edit_plan>`). Returns the change's detail."""
    from mtrr_kg.adaptation import edit_change

    vv = _editable(book, rt, vehicle, kind)
    insert = _insertion(ports, actions)
    if action is not None:
        check_untouched(vv, action)
    if after is not None:
        check_not_behind(vv, after)
    change = edit_change(
        rt.plan,
        mission_id=rt.mission_id,
        mission_iri=rt.mission.iri,
        number=rt.changes + 1,
        vehicle=vv.vehicle.iri,
        kind=kind,  # type: ignore[arg-type]  # checked against EDIT_KINDS by _editable
        time=ports.clock(),
        target=action,
        after=after,
        insert=insert,
        reason=f"operator {kind} on the plan of {vehicle}",
    )
    apply_change(book, ports, rt, change)
    return {"number": change.number, **change.detail}


def _editable(book: Book, rt: MissionRuntime, vehicle: str, kind: str) -> VirtualVehicle:
    """The virtual vehicle whose plan the edit changes; MissionError saying why it cannot."""
    from mtrr_kg.adaptation import EDIT_KINDS

    mission_id = rt.mission_id
    vv = rt.by_codename(vehicle)
    if vv is None:
        raise UnknownVehicle(f"vehicle {vehicle} is not in mission {mission_id!r}")
    if vv.plan_state in (PlanState.FAILED, PlanState.ABORTED):
        raise MissionError(
            f"the plan of {vehicle} in mission {mission_id!r} is {vv.plan_state}: "
            "reassign its work instead of editing it"
        )
    if kind not in EDIT_KINDS:
        raise MissionError(f"unknown edit {kind!r} (known: {', '.join(EDIT_KINDS)})")
    if rt.mode == "full":
        raise MissionError(
            f"mission {mission_id!r} runs in full mode: each vehicle holds its whole plan, which "
            "an edit cannot change (edits need task mode)"
        )
    if book.vehicle_mission.get(vv.codename) not in (None, mission_id):
        raise MissionError(
            f"{vehicle} has joined mission {book.vehicle_mission[vv.codename]!r} since its plan here ended"
        )
    return vv


def _insertion(ports: Ports, actions: Graph | str | Path | None) -> Graph | None:
    """The actions an edit inserts, read within the plan limits (None: nothing inserted)."""
    if actions is not None and input_size(actions) > ports.limits.max_plan_bytes:
        raise MissionError(
            f"the actions to insert are {input_size(actions)} bytes, over the plan limit of "
            f"{ports.limits.max_plan_bytes}"
        )
    return None if actions is None else read_plan_input(actions, "edit actions", ports.limits)


def check_untouched(vv: VirtualVehicle, action: str) -> None:
    """An edit may withdraw only work the vehicle has not started: no step dispatched or final."""
    for t in vv.tasks:
        if t.task == action or t.params.get("parent") == action:
            state = vv.states[t.task]
            if state is not TaskState.PENDING:
                raise MissionError(
                    f"action {action} of {vv.codename} is already {state.value} ({t.task}): "
                    "only work not yet sent can be replaced or skipped"
                )


def check_not_behind(vv: VirtualVehicle, after: str) -> None:
    """An insertion point may not lie behind the vehicle's current high-level action."""
    cur = vv.current()
    if cur is None:
        return
    current_high = cur.params.get("parent") if isinstance(cur.params.get("parent"), str) else cur.task
    order = [t.params.get("parent") or t.task for t in vv.tasks]
    if after in order and current_high in order and order.index(after) < order.index(current_high):
        raise MissionError(
            f"action {after} of {vv.codename} is behind its current action {current_high}: "
            "insert after the current action or a later one"
        )


def apply_change(book: Book, ports: Ports, rt: MissionRuntime, change: PlanChange) -> None:
    """Validate and commit ``change`` (see :func:`validate_change`, :func:`commit_change`)."""
    commit_change(book, ports, rt, change, validate_change(book, rt, change))


def validate_change(book: Book, rt: MissionRuntime, change: PlanChange) -> Graph:
    """The plan after ``change``, when it conforms to the plan shapes; MissionError otherwise."""
    changed = change.changed(rt.plan)
    report = validate_plan(changed, book.fleet_graph)
    problems = [p.text() for p in report.problems]  # as `mtrr validate` explains them
    if rt.mode == "full":
        owner = {str(a): str(v) for a, v in changed.subject_objects(vocab.assignedTo)}
        problems += [
            f"action {a.iri} depends on {d}, an action of another vehicle: full mode cannot hold a task back"
            for a, d in cross_vehicle_dependencies(change.actions, owner)
        ]
    if problems:
        raise MissionError(
            f"plan change {change.number} of mission {rt.mission_id!r} refused: the plan after it "
            "does not conform:\n" + "\n".join(f"  - {p}" for p in problems)
        )
    return changed


def commit_change(book: Book, ports: Ports, rt: MissionRuntime, change: PlanChange, changed: Graph) -> None:
    """Write a validated change: the history first (the change, its new actions PENDING,
    withdrawn ones SKIPPED, one transaction: the record the graph and a restart follow), then
    the virtual vehicles (from the changed plan, in memory); the graph writer then writes the
    mission graph from the journal (a graph that refuses: later, with the writer's backoff).
    Notifies and dispatches what the change released."""
    from mtrr_kg.adaptation import to_ntriples

    now = ports.clock()
    with ports.history.batch() as b:
        b.record_plan_change(
            rt.mission_id,
            change.number,
            kind=change.kind,
            agent=change.agent,
            time=change.time,
            detail=change.detail,
            removed=to_ntriples(change.removed),
            added=to_ntriples(change.added),
            actions=change.actions,
        )
        for iri in change.withdrawn:
            b.set_task_state(rt.mission_id, iri, TaskState.SKIPPED, now)
    rt.plan = changed
    rt.changes = change.number
    replan(book, rt)
    # The mission graph takes the change from the journal, with the writer's batching, watermark
    # and backoff; flushed now so that the graph shows it when the operator is told. A graph that
    # refuses leaves it in the journal: the writer's next write (or a restart's replay) carries it.
    try:
        ports.writer.flush()
    except StoreError as exc:
        log.error("plan change %d of mission %r not yet in the graph: %s", change.number, rt.mission_id, exc)
    kind = "reassigned" if change.kind == "reassign" else "plan_edited"
    vehicle = rt.vehicles.get(str(change.detail.get("to") or change.detail.get("vehicle")))
    ports.notify(
        kind,
        rt.mission_id,
        vehicle.codename if vehicle else None,
        {"number": change.number, "change": str(change.node), **change.detail},
    )
    ports.writer.notify()
    if rt.state is MissionState.ACTIVE:
        dispatch(ports, rt, list(rt.vehicles.values()))


def replan(book: Book, rt: MissionRuntime) -> None:
    """Rebuild every vehicle's task list (after a change), keeping states: the dispatch query,
    run over the changed plan and the fleet in memory (the graph store may be behind)."""
    from mtrr_kg.store.memory import MemoryStore

    mgraph = vocab.mission_graph(rt.mission_id)
    store = MemoryStore()
    try:
        store.load(rt.plan.serialize(format="nt"), format="ntriples", graph=mgraph)
        store.load(book.fleet_graph.serialize(format="nt"), format="ntriples", graph=vocab.FLEET_GRAPH)
        fresh = build_virtual_vehicles(
            store, rt.mission_id, {iri: vv.vehicle for iri, vv in rt.vehicles.items()}
        )
    finally:
        store.close()
    for iri, vv in rt.vehicles.items():
        was_finished = vv.finished
        vv.replan(fresh[iri].tasks)
        if was_finished and not vv.finished:
            book.vehicle_mission[vv.codename] = rt.mission_id
        elif vv.finished:
            book.release(vv)
    current = {c.task for vv in rt.vehicles.values() if (c := vv.pending_dispatch()) is not None}
    for task in [t for t in rt.waiting if t not in current]:
        del rt.waiting[task]
