"""What vehicles report: task status, state vectors, events — and the gate before them.

Every report arrives through :func:`on_report`: the gate (registration, size, rate:
mtrr_kg/gate.py) before any parse, the wire check (mtrr_kg/protocol.py), then the handler under
:func:`guard`, which never lets a transport thread die. A report is committed to history (the
journal of record) before it is acknowledged and, but for the hand-over, before anything reacts to it:

- a task status is decided first (:func:`decide`, pure), then the report row and the task states
  are committed in one transaction, then the plan controller moves and the next task goes out —
  except a COMPLETED followed by the vehicle's next task (the hand-over): that task goes out on the
  decision, and the report is committed with its dispatch record once the transport handed it over,
  the report's acknowledgement held until then (mtrr_kg/mission/handover.py);
- a state vector is committed (at once, or group-committed by :func:`flush_intake`) and the graph
  writer told;
- an event is stored, then notified.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from datetime import datetime
from typing import Any, TypeVar

from mtrr_kg import protocol, vocab
from mtrr_kg.errors import HistoryRefused, MessageError, MtrrError, StoreError, StoreUnavailable
from mtrr_kg.fleet import PlanState, VirtualVehicle
from mtrr_kg.mission import ending, handover, proposals
from mtrr_kg.mission.dispatch import dispatch, mission_states, release_waiting, touched, waits_for
from mtrr_kg.mission.fleet import heard
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book, MissionRuntime
from mtrr_kg.model import (
    EventReport,
    MissionState,
    StateVector,
    Task,
    TaskState,
    TaskStatus,
    TaskStatusReport,
)
from mtrr_kg.timing import Stopwatch

log = logging.getLogger("mtrr_kg.manager")

R = TypeVar("R")


# ---------------------------------------------------------------------- the way in
def on_report(
    book: Book,
    ports: Ports,
    topic: str,
    payload: bytes,
    parse: Callable[[str, bytes], R],
    handle: Callable[[R], object],
) -> None:
    """Transport handler for one vehicle topic: the gate, then ``parse``, then ``handle`` under
    :func:`guard`; never raises (but a store error when :attr:`Settings.propagate_store_errors`)."""
    if not within_limits(book, ports, topic, payload):
        return
    try:
        report = parse(topic, payload)
    except MessageError as exc:
        refuse_message(ports, topic, exc)
        return
    guard(ports, handle, report)


def within_limits(book: Book, ports: Ports, topic: str, payload: bytes) -> bool:
    # Checked before parsing (mtrr_kg/gate.py): a report from an unregistered vehicle, too
    # frequent or oversized costs no parse and no write, and one notification per burst at most.
    refusal = ports.gate.check(topic, payload)
    if refusal is None:
        if ports.settings.accept_unregistered:
            announce(book, ports, topic)
        return True
    if refusal.notify:
        log.warning("refused message on %s: %s", topic[:300], refusal.reason)
        guard(ports, ports.notify, refusal.kind, None, refusal.vehicle, refusal.detail)
    return False


def announce(book: Book, ports: Ports, topic: str) -> None:
    """Under ``accept_unregistered``: the first report of an unknown codename makes it known under
    its minted IRI (the one the graph writer would mint), until a fleet description registers it."""
    try:
        codename = protocol.vehicle_of(topic)[0]
    except MessageError:
        return
    if codename in book.codename_iris:
        return
    with ports.locked():
        if codename not in book.codename_iris:
            book.codename_iris[codename] = str(vocab.data_iri("vehicle", codename))
            guard(ports, ports.notify, "vehicle_announced", None, codename, {"topic": topic})


def refuse_message(ports: Ports, topic: str, exc: MessageError) -> None:
    log.warning("refused message on %s: %s", topic, exc)
    try:
        vehicle = protocol.vehicle_of(topic)[0]
    except MessageError:
        vehicle = None
    guard(ports, ports.notify, "message_refused", None, vehicle, {"topic": topic, "reason": str(exc)})


def guard(ports: Ports, func: Callable[..., Any], *args: Any) -> None:
    # A transport handler must never die: a store outage or a bug in one report is logged and
    # notified, and the manager goes on with the next message.
    try:
        func(*args)
    except HistoryRefused as exc:
        # Refused for good (it would fail again): not left for redelivery, the operator is told.
        if args and func != ports.notify:
            not_stored(ports, args[0], exc)
        else:
            log.error("%s failed: %s", getattr(func, "__name__", func), exc)
    except StoreError as exc:
        log.error("%s failed: %s", getattr(func, "__name__", func), exc)
        if ports.settings.propagate_store_errors:
            raise
    except MtrrError as exc:
        log.error("%s failed: %s", getattr(func, "__name__", func), exc)
    except Exception:
        log.exception("unexpected error in %s", getattr(func, "__name__", func))


def not_stored(ports: Ports, report: object, exc: HistoryRefused) -> None:
    """A report the history refuses for good: logged and notified (one per burst), not retried."""
    vehicle = getattr(report, "vehicle", None)
    msg_id = getattr(report, "msg_id", None)
    log.error("report %r of %s not stored: %s", msg_id, vehicle, exc)
    if ports.gate.throttle.refused(("not_stored", str(vehicle))) is not None:
        detail = {"msg_id": msg_id, "reason": str(exc)[:1000]}
        guard(ports, ports.notify, "report_not_stored", None, vehicle, detail)


def stamped_ahead(
    book: Book, ports: Ports, report: str, vehicle: str, msg_id: str, stamped: datetime, *, refuse: bool
) -> bool:
    """Whether a report is stamped beyond the tolerance ahead of the manager's clock; if so it is
    counted and, first of a run, notified (``clock_skew``) and logged (mtrr_kg/clock.py)."""
    flag = ports.future_stamps.check(vehicle, stamped, ports.clock())
    if flag is None:
        return False
    if flag.first:
        detail = flag.detail(report, msg_id, refused=refuse)
        log.warning("%s", detail["reason"])
        ports.notify("clock_skew", book.vehicle_mission.get(vehicle), vehicle, detail)
    return True


# ---------------------------------------------------------------------- task status
@dataclass(frozen=True)
class Decision:
    """What a task status report will do, computed before anything is written."""

    accepted: bool
    note: str | None = None
    task_state: TaskState | None = None
    plan_end: str | None = None  # PlanState when the vehicle plan ends
    notify: bool = False  # a refusal the operator is told about (not a mere late duplicate)


class _Rollback(Exception):
    """Raised inside a history batch to discard it (a duplicate report)."""


def task_status(book: Book, ports: Ports, r: TaskStatusReport) -> str:
    """Store a task status report and react (see :meth:`MissionManager.handle_task_status
    <mtrr_kg.mission.front.MissionManager.handle_task_status>`); under the lock."""
    watch = Stopwatch()
    heard(book, ports, r.vehicle)
    stamped_ahead(book, ports, "task status", r.vehicle, r.msg_id, r.time, refuse=False)
    rt = book.missions.get(r.mission)
    vv = rt.by_codename(r.vehicle) if rt else None
    task = vv.task(r.task) if vv else None
    watch.lap("vehicle_info")
    if handover.repeat(book, ports, r):
        return "duplicate"  # of a report held for the hand-over: acknowledged with it
    if book.held:
        # This vehicle's earlier report, if still held, is committed first: its history stays in
        # the order its reports arrived.
        _settle_before(book, ports, r)
    if rt is None or vv is None or task is None:
        return _refuse_status(ports, r, rt, vv)
    if _handed_over_before(book, rt, vv, task):
        _take_hand_over_as_done(book, ports, rt, vv, task)
    decision = decide(rt, vv, task, r.status)
    # A hand-over moves the plan before its commit: a msg_id the history holds already (a copy of a
    # report stored as refused, delivered again) is told from it first, and stays a duplicate.
    if _hands_over(rt, vv, r.status, decision) and not ports.history.has_status(r.vehicle, r.msg_id):
        return _hand_over(book, ports, r, rt, vv, task, decision, watch)
    if not _record_status(book, ports, r, rt, vv, task, decision):
        return "duplicate"
    watch.lap("store_status")
    ports.writer.notify()
    if not decision.accepted:
        if decision.notify and ports.gate.throttle.refused(("not_accepted", r.vehicle)) is not None:
            detail = {"task": r.task, "status": r.status.value, "reason": decision.note}
            ports.notify("report_not_accepted", rt.mission_id, r.vehicle, detail)
        ports.ledger.add(rt.mission_id, "task_report", watch.finish())
        return "stale"
    # Apply the decision to the in-memory plan controller (history already has it).
    ended = _apply(rt, vv, task, r.status, decision)
    watch.lap("other")
    _notify_status(ports, rt, vv, task, r.status, ended)
    watch.lap("notify")
    _next_action(ports, rt, vv, task, r.status)
    watch.lap("next_action")
    if ended:
        _plan_over(book, ports, rt, vv, task, r)
        # The last report of a mission also decides its end: kept apart so it does not pass for
        # the report's own "other".
        watch.lap("mission_end")
    ports.observers.tasks_changed(rt.mission_id)
    ports.ledger.add(rt.mission_id, "task_report", watch.finish())
    return "accepted"


def _settle_before(book: Book, ports: Ports, r: TaskStatusReport) -> None:
    """Commit the vehicle's held report before ``r``. Its failure is not ``r``'s: it is raised as a
    temporary error (never HistoryRefused, which :func:`guard` would blame on ``r`` and let the
    transport acknowledge), so ``r`` is left unacknowledged and comes again after the outage."""
    try:
        handover.settle(book, ports, r.vehicle)
    except StoreError as exc:
        raise StoreUnavailable(
            f"task report {r.msg_id!r} of {r.vehicle} not taken: the vehicle's earlier report could "
            f"not be committed first ({exc})"
        ) from exc


def note_restored(book: Book, mission_ids: list[str]) -> None:
    """Remember each restored vehicle's current task (:attr:`Book.restored`)."""
    for mission_id in mission_ids:
        rt = book.missions.get(mission_id)
        for vv in rt.vehicles.values() if rt is not None else ():
            if (cur := vv.current()) is not None:
                book.restored[(mission_id, vv.codename)] = cur.task


def _handed_over_before(book: Book, rt: MissionRuntime, vv: VirtualVehicle, task: Task) -> bool:
    """Whether a report of ``task`` shows that the vehicle has it although the manager's plan
    controller is one task behind: the vehicle's current task is the one it had when the mission was
    restored, ``task`` is the next one (task mode), never sent by this manager, and free of unmet
    mtrr:dependsOn once the current one is done. Only a hand-over whose COMPLETED was never recorded
    (its commit lost in a crash, and the broker's session lost or expired so that it was not
    delivered again: docs/protocol.md) leaves a vehicle so; without a restore, a report of a task
    not sent is refused as any."""
    if rt.mode != "task" or rt.state is not MissionState.ACTIVE or vv.finished:
        return False
    cur = vv.current()
    if cur is None or book.restored.get((rt.mission_id, vv.codename)) != cur.task:
        return False
    nxt = vv.cursor + 1
    if cur is None or nxt >= len(vv.tasks) or vv.tasks[nxt].task != task.task:
        return False
    if vv.states[cur.task] not in (TaskState.DISPATCHED, TaskState.RUNNING):
        return False
    if vv.states[task.task] is not TaskState.PENDING:
        return False
    states = mission_states(rt)
    states[cur.task] = TaskState.COMPLETED
    return not waits_for(rt, task, states)


def _take_hand_over_as_done(
    book: Book, ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, task: Task
) -> None:
    """The vehicle reports its next task: its current one completed and the next was handed over.
    Both are recorded (one commit), the plan controller moves, and what the completion released is
    sent; the report is then decided as any."""
    done = vv.current()
    assert done is not None  # _handed_over_before
    now = ports.clock()
    with ports.history.batch() as b:
        b.set_task_state(rt.mission_id, done.task, TaskState.COMPLETED, now)
        b.record_dispatch(rt.mission_id, vv.vehicle.iri, task, now)
        b.set_task_state(rt.mission_id, task.task, TaskState.DISPATCHED, now)
    log.warning(
        "%s reports %s of mission %r: %s taken as completed and %s as dispatched (their record was lost)",
        vv.codename,
        task.task,
        rt.mission_id,
        done.task,
        task.task,
    )
    del book.restored[(rt.mission_id, vv.codename)]
    vv.complete_current()
    vv.mark_dispatched()
    if rt.waiting:
        release_waiting(ports, rt, touched(rt, done))
    ports.observers.tasks_changed(rt.mission_id)


def _hands_over(rt: MissionRuntime, vv: VirtualVehicle, status: TaskStatus, decision: Decision) -> bool:
    """Whether an accepted report is a hand-over: a COMPLETED in task mode after which the vehicle
    has a next task (mtrr_kg/mission/handover.py)."""
    return (
        decision.task_state is TaskState.COMPLETED
        and status is TaskStatus.COMPLETED
        and rt.mode == "task"
        and rt.state is MissionState.ACTIVE
        and vv.cursor + 1 < len(vv.tasks)
    )


def _hand_over(
    book: Book,
    ports: Ports,
    r: TaskStatusReport,
    rt: MissionRuntime,
    vv: VirtualVehicle,
    task: Task,
    decision: Decision,
    watch: Stopwatch,
) -> str:
    """A COMPLETED followed by the vehicle's next task: the report is held, the plan controller moves,
    the next task goes out, and the report is committed with its dispatch record once the transport
    handed the task over; its acknowledgement waits for that commit (mtrr_kg/mission/handover.py)."""
    held = handover.hold(book, ports, r, vv, task)
    _apply(rt, vv, task, r.status, decision)  # the plan goes on: a next task follows (_hands_over)
    watch.lap("other")
    sent = dispatch(ports, rt, [vv], carry=held).get(vv.codename)
    watch.lap("next_action")
    if not held.settled and not vv.dispatched:
        # The next task is held back (mtrr:dependsOn): nothing carries the report, it is committed now.
        # (Dispatched but not settled: the commit comes with the broker's PUBACK, on its thread.)
        handover.commit(ports, held)
        watch.lap("store_status")
    if rt.waiting:
        release_waiting(ports, rt, touched(rt, task))
    if sent is None:  # else dispatch() told the observers (the console rebuilds its view each time)
        ports.observers.tasks_changed(rt.mission_id)
    ports.ledger.add(rt.mission_id, "task_report", watch.finish())
    return "accepted"


def _refuse_status(
    ports: Ports, r: TaskStatusReport, rt: MissionRuntime | None, vv: VirtualVehicle | None
) -> str:
    """A report for an unknown mission, vehicle or task: recorded as not accepted, notified."""
    reason = (
        f"unknown mission {r.mission!r}"
        if rt is None
        else f"vehicle {r.vehicle} is not in mission {r.mission!r}"
        if vv is None
        else f"task {r.task} is not in the plan of {r.vehicle} in mission {r.mission!r}"
    )
    if not ports.history.append_status(r, accepted=False, note=reason):
        return "duplicate"
    ports.notify("report_refused", r.mission if rt else None, r.vehicle, {"reason": reason, "task": r.task})
    return "refused"


def _record_status(
    book: Book,
    ports: Ports,
    r: TaskStatusReport,
    rt: MissionRuntime,
    vv: VirtualVehicle,
    task: Task,
    decision: Decision,
) -> bool:
    """Commit the report and the task states it decides in one transaction; False for a duplicate
    (rolled back: nothing changes)."""
    now = ports.clock()
    try:
        with ports.history.batch() as b:
            # The vehicle's IRI is journaled with the report (the graph names it so, live or replayed).
            iri = book.codename_iris.get(r.vehicle, vv.vehicle.iri)
            if not b.append_status(r, accepted=decision.accepted, note=decision.note, vehicle_iri=iri):
                raise _Rollback
            if decision.task_state is not None:
                b.set_task_state(rt.mission_id, task.task, decision.task_state, now)
                if decision.plan_end is not None:
                    for t in vv.tasks[vv.cursor + 1 :]:
                        if not vv.states[t.task].is_final:
                            b.set_task_state(rt.mission_id, t.task, TaskState.SKIPPED, now)
    except _Rollback:
        return False
    return True


def _apply(
    rt: MissionRuntime, vv: VirtualVehicle, task: Task, status: TaskStatus, decision: Decision
) -> bool:
    """Move the plan controller as the accepted report says; returns whether its plan ended."""
    if status is TaskStatus.RUNNING:
        vv.states[task.task] = TaskState.RUNNING
        return False
    if status is TaskStatus.COMPLETED:
        if rt.mode == "full":
            vv.states[task.task] = TaskState.COMPLETED
            while vv.cursor < len(vv.tasks) and vv.states[vv.tasks[vv.cursor].task] is TaskState.COMPLETED:
                vv.cursor += 1
            if vv.cursor >= len(vv.tasks):
                vv.plan_state = PlanState.COMPLETED
        else:
            vv.complete_current()
        return vv.finished
    vv.end(decision.plan_end or PlanState.FAILED, decision.task_state or TaskState.FAILED)
    return True


def _notify_status(
    ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, task: Task, status: TaskStatus, ended: bool
) -> None:
    if status is TaskStatus.FAILED:
        ports.notify("task_failed", rt.mission_id, vv.codename, {"task": task.task, "type": task.type})
    elif status is TaskStatus.ABORTED:
        ports.notify("task_aborted", rt.mission_id, vv.codename, {"task": task.task, "type": task.type})
    if ended:
        ports.notify(
            "vehicle_plan_finished",
            rt.mission_id,
            vv.codename,
            {"outcome": vv.plan_state, "tasks": len(vv.tasks)},
        )


def _next_action(
    ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, task: Task, status: TaskStatus
) -> None:
    """After a COMPLETED: the vehicle's next task (task mode), and what the completion released."""
    if status is not TaskStatus.COMPLETED or rt.state is not MissionState.ACTIVE:
        return
    if rt.mode == "task" and vv.pending_dispatch():
        dispatch(ports, rt, [vv])
    if rt.waiting:
        release_waiting(ports, rt, touched(rt, task))


def _plan_over(
    book: Book, ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, task: Task, r: TaskStatusReport
) -> None:
    """A vehicle's plan ended with this report: release it, propose its undone work (a failure or
    an abort), move proposals forward, and end the mission if that was the last plan."""
    book.release(vv)
    lost = rt.proposals.get(vv.vehicle.iri)
    if lost is not None and lost.lost and vv.plan_state == PlanState.COMPLETED:
        # It was judged lost but finished its plan: nothing left to take over.
        del rt.proposals[vv.vehicle.iri]
        ports.notify("reassignment_withdrawn", rt.mission_id, vv.codename, {"reason": "plan completed"})
    if r.status in (TaskStatus.FAILED, TaskStatus.ABORTED):
        proposals.orphan(
            ports,
            rt,
            vv,
            f"task {task.task} {r.status.value} on {vv.codename}",
            str(vocab.data_iri("status", r.vehicle, r.msg_id)),
        )
    proposals.adapt(book, ports, rt)
    ending.check_mission_end(book, ports, rt)


def decide(rt: MissionRuntime, vv: VirtualVehicle, task: Task, status: TaskStatus) -> Decision:
    """What a report for ``task`` does, given the plan controller's state (pure)."""
    if not rt.state.is_active:
        return Decision(False, f"mission is {rt.state.value}")
    if vv.finished:
        return Decision(False, f"the vehicle plan is {vv.plan_state}")
    state = vv.states[task.task]
    if state.is_final:
        return Decision(False, f"task is already {state.value}")
    if state is TaskState.PENDING:
        # Never sent (a paused mission, a task held by mtrr:dependsOn, or simply ahead in the plan):
        # a vehicle cannot be working on it, so its status is not believed.
        return Decision(False, "task was never dispatched to the vehicle", notify=True)
    cur = vv.current()
    if rt.mode == "task" and (cur is None or cur.task != task.task):
        return Decision(False, "task is not the vehicle's current task")
    if status is TaskStatus.RUNNING:
        return Decision(True, None, TaskState.RUNNING)
    if status is TaskStatus.COMPLETED:
        return Decision(True, None, TaskState.COMPLETED)
    if status is TaskStatus.FAILED:
        return Decision(True, None, TaskState.FAILED, PlanState.FAILED)
    return Decision(True, None, TaskState.ABORTED, PlanState.ABORTED)


# ---------------------------------------------------------------------- state vectors
def handle_state_vector(book: Book, ports: Ports, vector: StateVector) -> None:
    """Take a state vector (under the lock; see :meth:`MissionManager.handle_state_vector
    <mtrr_kg.mission.front.MissionManager.handle_state_vector>`)."""
    if stamped_ahead(book, ports, "state vector", vector.vehicle, vector.msg_id, vector.time, refuse=True):
        heard(book, ports, vector.vehicle)  # it arrived: the vehicle is in contact, whatever its clock
        return
    ack = ports.transport.defer_ack() if ports.settings.intake_batch > 1 else None
    book.intake.append((vector, book.vehicle_mission.get(vector.vehicle), ack))
    # A vector owed an acknowledgement is committed at the end of its burst: the broker sends no more
    # than its in-flight window unacknowledged, so a timer would stall it.
    if len(book.intake) >= ports.settings.intake_batch or (
        ack is not None and not ports.transport.more_waiting()
    ):
        flush_intake(book, ports)
    heard(book, ports, vector.vehicle)


def flush_intake(book: Book, ports: Ports) -> int:
    """Commit the held state vectors (under the lock), then acknowledge those that wait for it;
    returns how many were new."""
    if not book.intake:
        return 0
    held, book.intake = book.intake, []
    batch = [(v, m) for v, m, _ in held]
    watch = Stopwatch()
    try:
        try:
            stored = ports.history.append_state_vectors(batch, book.journal_iris())
        except HistoryRefused:
            # One vector the history refuses (a value it cannot hold) must not take the batch with
            # it: each is stored on its own, and only the refused ones are lost, each notified.
            stored = _store_each(book, ports, batch)
    except BaseException:
        # Nothing of the batch is durable: vectors still owed an acknowledgement are held for the
        # next flush (the broker's in-flight window bounds them); the others are lost, as before.
        book.intake = [item for item in held if item[2] is not None] + book.intake
        raise
    watch.lap("history")
    # In arrival order, together (one socket write for the group where the transport can); the
    # transport keeps MQTT's order across topics.
    acks = [ack for _, _, ack in held if ack is not None]
    if acks:
        ports.transport.ack_all(acks)
    ports.writer.notify()
    watch.lap("graph")
    # Salinity is a property of the vector's node (no second write, unlike the seed, where it took
    # a separate ontology call): nothing is spent on it here; the plume rules read it later.
    watch.lap("salinity")
    laps = watch.finish()
    ports.observers.vectors_committed(
        [v for v, _ in batch]
    )  # after the laps: the console's cost is not intake's
    per_mission: dict[str | None, int] = {}
    for _, mission_id in batch:
        per_mission[mission_id] = per_mission.get(mission_id, 0) + 1
    for mission_id, n in per_mission.items():
        share = n / len(batch)
        ports.ledger.add(mission_id, "env_report", {k: v * share for k, v in laps.items()}, count=n)
    return stored


def _store_each(book: Book, ports: Ports, batch: list[tuple[StateVector, str | None]]) -> int:
    stored = 0
    for item in batch:
        try:
            stored += ports.history.append_state_vectors([item], book.journal_iris())
        except HistoryRefused as exc:
            not_stored(ports, item[0], exc)
    return stored


# ---------------------------------------------------------------------- events
def handle_event(book: Book, ports: Ports, event: EventReport) -> bool:
    """Store a vehicle's event report and notify the operator (under the lock). False: a duplicate."""
    heard(book, ports, event.vehicle)
    stamped_ahead(book, ports, "event", event.vehicle, event.msg_id, event.time, refuse=False)
    watch = Stopwatch()
    mission_id = book.vehicle_mission.get(event.vehicle)
    if not ports.history.append_event(event, mission_id, book.journal_iris().get(event.vehicle)):
        return False
    watch.lap("store_event")
    ports.writer.notify()
    ports.notify(
        "vehicle_event",
        mission_id,
        event.vehicle,
        {"type": event.type, "severity": event.severity, "description": event.description},
    )
    watch.lap("notify")
    ports.ledger.add(mission_id, "event_report", watch.finish())
    return True
