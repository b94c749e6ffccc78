"""The hand-over: an accepted COMPLETED whose commit rides with the dispatch of the vehicle's next task.

In task mode a COMPLETED report is followed by the vehicle's next task. Committing the report first
put one fsync'd history commit before every hand-over. Instead, the report is *held*
(:class:`HeldReport`): the manager decides it, moves the plan controller, publishes the next task at
once, and commits the report, its task state and the dispatch record **in one transaction** when the
transport has handed the task over (``on_sent``: the broker's PUBACK for MQTT QoS 1, at once in
process). The report's own acknowledgement (MQTT PUBACK) is taken from the transport
(:meth:`~mtrr_kg.transport.base.Transport.defer_ack`) and sent only after that commit, so
"acknowledged ⇒ durable" still holds.

What a kill -9 leaves, at each point (tests/test_crash_handover.py):

- before the next task went out, or after it went out but before the commit: the report is neither
  committed nor acknowledged. The broker delivers it again to the restarted manager, which restores
  the vehicle at the completed task (its dispatch recorded), takes the report again and publishes the
  next task again: the **same message** (same mission, task and seq), which a vehicle ignores
  (docs/protocol.md, *Idempotency*; the simulator does). The next task is dispatched at least once.
- after the commit, before the acknowledgement: the redelivered report is a duplicate ``msg_id``;
  the restored vehicle is at the next task, recorded as dispatched: nothing is sent again.

While a report is held the plan controller in memory is ahead of the history. Three rules keep them
in agreement:

- a repeat of a held report (a redelivery after a lost connection) is a duplicate; its
  acknowledgement waits for the held commit too (:func:`repeat`);
- the dispatch record writes DISPATCHED only when the task is still DISPATCHED in memory at the
  commit (a RUNNING report or an abort that came first is not overwritten: :func:`write_dispatches`);
- anything else that writes the vehicle's or the mission's history first commits what is held
  (:func:`settle`: the operator's abort, pause, resume, reassign and plan edits, a later report of the
  same vehicle, the end of a lost vehicle's plan before its work is reassigned, the manager's close),
  or waits for its commit under way. The serve loop's tick (:func:`settle_due`) commits only what
  has been held for :data:`DUE_AFTER` seconds (a PUBACK that is late, a commit that failed), and
  never waits for a commit under way.

A commit that fails is handled as the same report would be on its own (docs/protocol.md):

- refused for good (:class:`~mtrr_kg.errors.HistoryRefused`, a report the history cannot hold): the
  report is not stored (``report_not_stored``, as for any report) and its acknowledgements are sent;
  the task states and dispatch records it carried are committed without its row, so that the
  history agrees with the next task that went out. It is no longer held.
- any other failure (an outage): the report stays held and is retried (by the next report of the
  vehicle, an operator command, the tick), but its acknowledgements are abandoned at once, so that
  it does not hold back every later acknowledgement of the connection (the broker's in-flight
  window would fill and stop all delivery). The broker delivers it again after a reconnection:
  a duplicate once the retry committed it, else a repeat that waits for that commit (:func:`repeat`).

The commit that comes with the transport's acknowledgement (:func:`commit_unlocked`, on the MQTT
callback thread) runs outside the manager's lock: under the lock it fsync'd while the next report
waited for the lock, which put one fsync back into the next hand-over.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Iterable
from dataclasses import dataclass, field
from datetime import datetime

from mtrr_kg.errors import HistoryRefused, MtrrError, StoreError
from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import Book
from mtrr_kg.model import Task, TaskState, TaskStatusReport
from mtrr_kg.store.history import HistoryBatch
from mtrr_kg.transport.base import AckToken

#: One vehicle's dispatch the transport handed over: its IRI, the tasks sent, its virtual vehicle.
Handed = tuple[str, list[Task], VirtualVehicle | None]

log = logging.getLogger("mtrr_kg.manager")

#: Seconds a report stays held before the serve loop's tick commits it without its dispatch: longer
#: than a broker's PUBACK normally takes, so that the tick does not undo the hand-over.
DUE_AFTER = 1.0
#: Seconds between two log lines about the same held report that cannot be committed.
LOG_EVERY = 30.0


@dataclass(eq=False)
class HeldReport:
    """An accepted COMPLETED not yet committed, and what its commit owes.

    ``dispatch`` is filled when the transport handed the next task over and the commit that should
    have carried it failed: the retry writes it too."""

    report: TaskStatusReport
    mission_id: str
    #: The vehicle IRI the report is journaled with (the graph names it so, live or replayed).
    vehicle_iri: str
    #: The completed task and the time of the decision (the task state's time).
    task: str
    decided: datetime
    #: The virtual vehicle: the dispatch record reads its states at the commit.
    vv: VirtualVehicle
    #: Acknowledgements owed once committed: the report's, and those of its repeats.
    acks: list[AckToken] = field(default_factory=list)
    #: The book's held reports (:attr:`Book.held`), which the commit takes it out of.
    holder: dict[tuple[str, str], HeldReport] = field(default_factory=dict)
    dispatch: list[Handed] | None = None
    settled: bool = False
    #: Refused for good by the history: the retry writes the task states and dispatches, not the row.
    refused: bool = False
    #: :attr:`Ports.monotonic` time from which the tick commits it (:func:`settle_due`).
    due: float = 0.0
    #: :attr:`Ports.monotonic` time of the last log line about a failed commit (rate-limited).
    logged: float | None = None
    #: Set while no commit of it is under way (:func:`commit_unlocked` commits outside the lock).
    idle: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self.idle.set()

    @property
    def key(self) -> tuple[str, str]:
        return (self.report.vehicle, self.report.msg_id)

    def write(self, b: HistoryBatch) -> None:
        """The report row and the completed task's state, into ``b``.

        The row is not written again when the history holds its msg_id already; the state always is,
        so that the history agrees with the dispatch that went out. (A report whose msg_id the
        history held when it came is not handed over but dropped as a duplicate,
        mtrr_kg/mission/reports.py; one stored between that look-up and this commit cannot be, as
        the vehicle's reports are taken in turn.) A report the history refused for good
        (:attr:`refused`) writes no row."""
        if not self.refused:
            b.append_status(self.report, accepted=True, vehicle_iri=self.vehicle_iri)
        b.set_task_state(self.mission_id, self.task, TaskState.COMPLETED, self.decided)


def hold(book: Book, ports: Ports, report: TaskStatusReport, vv: VirtualVehicle, task: Task) -> HeldReport:
    """Hold an accepted COMPLETED of ``task``: its acknowledgement taken from the transport (when it
    has one), the report kept in :attr:`Book.held` until committed."""
    token = ports.transport.defer_ack()
    held = HeldReport(
        report,
        vv.mission_id,
        book.codename_iris.get(report.vehicle, vv.vehicle.iri),
        task.task,
        ports.clock(),
        vv,
        [token] if token is not None else [],
        book.held,
        due=ports.monotonic() + DUE_AFTER,
    )
    book.held[held.key] = held
    return held


def repeat(book: Book, ports: Ports, report: TaskStatusReport) -> bool:
    """Whether ``report`` repeats a held one; if so its acknowledgement waits for that commit."""
    held = book.held.get((report.vehicle, report.msg_id))
    if held is None:
        return False
    held.idle.wait()  # a commit under way on another thread: then it is no longer held
    if held.settled:
        return False  # committed: the history tells the duplicate, acknowledged as any
    token = ports.transport.defer_ack()
    if token is not None:
        held.acks.append(token)
    return True


def write_dispatches(b: HistoryBatch, mission_id: str, items: Iterable[Handed], now: datetime) -> None:
    """The dispatch records of ``items`` and each task's DISPATCHED state, unless its vehicle is
    already past it in memory (a RUNNING report, an abort, committed before the transport's
    acknowledgement came back)."""
    for vehicle_iri, tasks, vv in items:
        for t in tasks:
            b.record_dispatch(mission_id, vehicle_iri, t, now)
        for t in tasks:
            if vv is None or vv.states.get(t.task) is TaskState.DISPATCHED:
                b.set_task_state(mission_id, t.task, TaskState.DISPATCHED, now)


@dataclass(frozen=True)
class _Write:
    """What one commit of a held report writes: the dispatches, and the tasks still DISPATCHED in
    memory when it was claimed (under the lock)."""

    dispatches: list[Handed]
    dispatched: list[tuple[str, Task]]  # (vehicle IRI, task) whose DISPATCHED state is written


def _claim(held: HeldReport, dispatches: list[Handed] | None) -> _Write | None:
    """Under the lock: take ``held`` for one commit (None when committed or under way), reading the
    vehicles' states in memory now."""
    if held.settled or not held.idle.is_set():
        return None
    items = dispatches or held.dispatch or []
    still = [
        (iri, t)
        for iri, tasks, vv in items
        for t in tasks
        if vv is None or vv.states.get(t.task) is TaskState.DISPATCHED
    ]
    held.idle.clear()
    return _Write(items, still)


def _write(ports: Ports, held: HeldReport, w: _Write) -> None:
    """The commit of a claimed ``held`` (needs no lock: the history is thread-safe and nothing else
    writes this vehicle's history meanwhile, see :func:`settle`), then its acknowledgements.

    Refused for good (HistoryRefused): notified as not stored, acknowledged, and its task states and
    dispatches committed without its row; it is no longer held, and nothing is raised (a states-only
    commit refused too is logged and dropped). Any other failure: still held, remembering the
    dispatches for the retry, its acknowledgements abandoned; raised."""
    try:
        try:
            _transaction(ports, held, w)
        except HistoryRefused as exc:
            if held.refused:
                raise
            held.refused = True
            _not_stored(ports, held, exc)
            _transaction(ports, held, w)  # the states and dispatches, without the refused row
    except HistoryRefused as exc:
        log.error(
            "task states of report %r of %s not recorded (refused): %s",
            held.report.msg_id,
            held.report.vehicle,
            exc,
        )
    except BaseException:  # a failed commit (or a bug): still held, and no one waits for it forever
        held.dispatch = w.dispatches
        held.due = ports.monotonic() + DUE_AFTER
        _abandon(held)
        held.idle.set()
        raise
    held.settled = True
    held.holder.pop(held.key, None)
    held.idle.set()
    # The graph writer is told by the history's journal listener, after the commit.
    for token in held.acks:  # in arrival order; the transport keeps MQTT's order across topics
        token.ack()
    held.acks.clear()


def _transaction(ports: Ports, held: HeldReport, w: _Write) -> None:
    now = ports.clock()
    with ports.history.batch() as b:
        held.write(b)
        for vehicle_iri, tasks, _ in w.dispatches:
            for t in tasks:
                b.record_dispatch(held.mission_id, vehicle_iri, t, now)
        for _, t in w.dispatched:
            b.set_task_state(held.mission_id, t.task, TaskState.DISPATCHED, now)


def _abandon(held: HeldReport) -> None:
    """Leave the report and its repeats unacknowledged (the broker delivers them again after a
    reconnection), so that they hold back no later acknowledgement while the commit is retried."""
    acks, held.acks = held.acks, []
    for token in acks:
        token.abandon()


def _not_stored(ports: Ports, held: HeldReport, exc: HistoryRefused) -> None:
    """The held report refused for good: logged, its acknowledgements sent (it is not retried, as
    any report refused so), and ``report_not_stored`` notified (one per burst, as for any report)."""
    vehicle, msg_id = held.report.vehicle, held.report.msg_id
    log.error("report %r of %s not stored: %s", msg_id, vehicle, exc)
    acks, held.acks = held.acks, []
    for token in acks:
        token.ack()
    if ports.gate.throttle.refused(("not_stored", vehicle)) is not None:
        detail = {"msg_id": msg_id, "reason": str(exc)[:1000]}
        try:
            ports.notify("report_not_stored", held.mission_id, vehicle, detail)
        except MtrrError as err:
            log.error("notification report_not_stored failed: %s", err)


def commit(ports: Ports, held: HeldReport, dispatches: list[Handed] | None = None) -> None:
    """Commit ``held`` (with ``dispatches`` handed over, in the same transaction), then acknowledge
    it and its repeats (under the lock; a commit under way on another thread is waited for). Raises
    StoreError, keeping it held and remembering ``dispatches`` for the retry."""
    held.idle.wait()
    w = _claim(held, dispatches)
    if w is not None:
        _write(ports, held, w)


def commit_unlocked(ports: Ports, held: HeldReport, dispatches: list[Handed]) -> bool:
    """The transport's ``on_sent`` of a hand-over (on its thread): claim ``held`` under the lock,
    then commit it *outside* the lock, so that the fsync does not hold up the next report. False
    when it was committed already (the dispatch is then recorded on its own)."""
    with ports.locked():
        w = _claim(held, dispatches)
    if w is None:
        return False
    try:
        _write(ports, held, w)
    except StoreError as exc:
        _failed(ports, held, exc)
    return True


def settle(book: Book, ports: Ports, vehicle: str | None = None) -> None:
    """Commit every held report (of ``vehicle`` only, when given) now, with what it owes. A dispatch
    not yet handed over is recorded by its own ``on_sent`` later, as any dispatch is. Raises the first
    StoreError after trying each (those that failed stay held; never HistoryRefused: a report
    refused for good is no longer held, see :func:`_write`)."""
    failed: StoreError | None = None
    for held in list(book.held.values()):
        if vehicle is not None and held.report.vehicle != vehicle:
            continue
        try:
            commit(ports, held)
        except StoreError as exc:
            _failed(ports, held, exc)
            failed = failed or exc
    if failed is not None:
        raise failed


def settle_due(book: Book, ports: Ports) -> int:
    """The serve loop's tick: commit the held reports due (held :data:`DUE_AFTER` seconds, or that
    long after their last failed commit) and not under way on another thread — never waiting for
    one. Never raises a StoreError (each failure is logged, rate-limited); returns how many are
    still held."""
    now = ports.monotonic()
    for held in list(book.held.values()):
        if held.due > now or not held.idle.is_set():
            continue
        try:
            commit(ports, held)
        except StoreError as exc:
            _failed(ports, held, exc)
    return len(book.held)


def _failed(ports: Ports, held: HeldReport, exc: StoreError) -> None:
    """Log a failed commit of ``held``: the first, then at most one line per :data:`LOG_EVERY`
    seconds (the tick retries it every :data:`DUE_AFTER` seconds during an outage)."""
    now = ports.monotonic()
    if held.logged is not None and now - held.logged < LOG_EVERY:
        return
    held.logged = now
    log.error("task report %r of %s not committed yet: %s", held.report.msg_id, held.report.vehicle, exc)
