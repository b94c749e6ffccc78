"""What is sent next: each vehicle's pending work, and the ``mtrr:dependsOn`` holds on it.

:func:`dispatch` publishes a vehicle's current task (task mode) or its whole plan (full mode),
holding back a task until what it depends on is done (:func:`waits_for`, :func:`done`);
:func:`release_waiting` sends held tasks once a completion released them. A dispatch is recorded in
history only once the transport has handed the message over (:func:`record_dispatch`).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

from rdflib import URIRef

from mtrr_kg import protocol, vocab
from mtrr_kg.adaptation import sequence_key
from mtrr_kg.errors import StoreError
from mtrr_kg.fleet import VirtualVehicle
from mtrr_kg.mission import handover
from mtrr_kg.mission.handover import Handed, HeldReport
from mtrr_kg.mission.ports import Ports
from mtrr_kg.mission.state import MissionRuntime
from mtrr_kg.model import Task, TaskState
from mtrr_kg.store.history import HistoryBatch

log = logging.getLogger("mtrr_kg.manager")


@dataclass
class _Group:
    """The dispatches of one :func:`dispatch` call handed over while it still runs (in process: at
    once), recorded together when it returns: a start's first tasks in one history commit, not one
    per vehicle. A hand-over that comes later (MQTT: the broker's PUBACK) is recorded on its own."""

    open: bool = True
    items: list[Handed] = field(default_factory=list)
    held: HeldReport | None = None


@dataclass
class Rider:
    """Rows that ride with the commit of a :func:`dispatch`'s records (a start's timings):
    :attr:`write` runs inside that transaction; :attr:`committed` tells afterwards whether it was
    committed (False: the commit failed, and the rider's rows are not in the history)."""

    what: str
    write: Callable[[HistoryBatch], None]
    committed: bool = False


def dispatch(
    ports: Ports,
    rt: MissionRuntime,
    vvs: list[VirtualVehicle],
    carry: HeldReport | None = None,
    also: Rider | None = None,
) -> dict[str, str | None]:
    """Publish each vehicle's pending work, its current task (task mode) or its whole plan (full
    mode). Returns codename → first task sent.

    The dispatch is recorded in history only once the transport has handed the message over (for
    MQTT QoS 1: the broker's PUBACK), so a recorded dispatch is one the broker holds; a crash
    before that leaves it unrecorded, and a restore sends it again. ``carry``, a held COMPLETED of
    one of ``vvs`` (mtrr_kg/mission/handover.py), is committed in that same transaction.

    What the transport hands over while this runs (in process: everything) is recorded in one
    commit when it returns, with what ``also`` writes (a start's timings), if every publication went
    out; ``also`` runs (in a commit of its own when nothing was handed over yet) either way, and
    :attr:`Rider.committed` says whether that commit succeeded (a failure is logged, not raised).
    """
    first: dict[str, str | None] = {}
    states: dict[str, TaskState] | None = None
    group = _Group()
    ok = False
    try:
        for vv in vvs:
            if states is None and rt.mode == "task" and (p := vv.pending_dispatch()) and dependencies(rt, p):
                states = mission_states(rt)  # once per call, only when some task has dependencies
            out = _message(ports, rt, vv, states)
            if out is None:
                first[vv.codename] = None
                continue
            tasks, message = out
            first[vv.codename] = tasks[0].task
            held = carry if carry is not None and carry.vv is vv else None
            item: Handed = (vv.vehicle.iri, tasks, vv)
            ports.transport.publish(
                protocol.tasks_topic(vv.codename),
                message,
                qos=1,
                on_sent=functools.partial(_handed_over, ports, group, rt.mission_id, item, held),
            )
        ok = True
    finally:
        # What was handed over is recorded even when a later publication failed.
        group.open = False
        extra = also if ok else None
        if group.items or extra is not None:
            record_dispatch(ports, rt.mission_id, group.items, group.held, extra)
    if any(first.values()):
        ports.observers.tasks_changed(rt.mission_id)
    return first


def _message(
    ports: Ports, rt: MissionRuntime, vv: VirtualVehicle, states: dict[str, TaskState] | None
) -> tuple[list[Task], dict[str, object]] | None:
    """What ``vv`` is sent now, marked DISPATCHED in memory: its current task (task mode) or its
    whole plan (full mode); None when nothing is pending or its task is held back."""
    if rt.mode == "full":
        tasks = _full_plan(vv)
        return (tasks, protocol.full_plan_message(rt.mission_id, tasks)) if tasks else None
    pending = vv.pending_dispatch()
    if pending is None or _held(ports, rt, vv, pending, states):
        return None
    task = vv.mark_dispatched()
    return [task], protocol.task_message(task)


def _handed_over(ports: Ports, group: _Group, mission_id: str, item: Handed, held: HeldReport | None) -> None:
    """The transport's ``on_sent`` of one dispatch (on the transport's thread for MQTT).

    While its :func:`dispatch` call still runs, the dispatch is collected, and recorded with the
    others when that call returns. Later, it is recorded at once, under the manager's lock. The one
    exception is a dispatch that carries a report still held for its hand-over: that report is
    committed with the dispatch record outside the lock (:func:`handover.commit_unlocked
    <mtrr_kg.mission.handover.commit_unlocked>`). If the report was committed already, the dispatch
    is recorded on its own."""
    with ports.locked():
        if group.open:
            group.items.append(item)
            group.held = group.held or held
            return
        if held is None or held.settled:
            record_dispatch(ports, mission_id, [item])
            return
    if not handover.commit_unlocked(ports, held, [item]):
        with ports.locked():
            record_dispatch(ports, mission_id, [item])


def _full_plan(vv: VirtualVehicle) -> list[Task]:
    """Full mode: the vehicle's unfinished tasks, marked DISPATCHED (empty when already sent)."""
    tasks = [t for t in vv.tasks[vv.cursor :] if not vv.states[t.task].is_final]
    if vv.dispatched or not tasks:
        return []
    vv.dispatched = True
    for t in tasks:
        vv.states[t.task] = TaskState.DISPATCHED
    return tasks


def _held(
    ports: Ports,
    rt: MissionRuntime,
    vv: VirtualVehicle,
    pending: Task,
    states: dict[str, TaskState] | None,
) -> bool:
    """Whether ``pending`` is held back by mtrr:dependsOn (notified once per change of what it waits
    for); a task no longer held leaves the mission's waiting list."""
    waits = waits_for(rt, pending, states) if states is not None else ()
    if waits:
        # mtrr:dependsOn: held back until what it depends on is COMPLETED (any vehicle).
        if rt.waiting.get(pending.task) != (vv.vehicle.iri, waits):
            rt.waiting[pending.task] = (vv.vehicle.iri, waits)
            ports.notify(
                "task_waiting",
                rt.mission_id,
                vv.codename,
                {"task": pending.task, "depends_on": list(waits)},
            )
        return True
    rt.waiting.pop(pending.task, None)
    return False


def record_dispatch(
    ports: Ports,
    mission_id: str,
    items: list[Handed],
    held: HeldReport | None = None,
    also: Rider | None = None,
) -> None:
    """Record dispatches the transport has handed over, in one transaction (runs on the transport's
    thread for MQTT, under the manager's lock through :attr:`Ports.guarded`), with the ``held``
    report that waited for them if it is still held. A task a vehicle is already past in memory
    keeps its later state. ``also`` writes into the same transaction (marked committed after it).
    A StoreError is logged, naming what was not recorded, not raised."""
    try:
        if held is not None and not held.settled:
            handover.commit(ports, held, items)
            items = []
        if not items and also is None:
            return
        now = ports.clock()
        with ports.history.batch() as b:
            handover.write_dispatches(b, mission_id, items, now)
            if also is not None:
                also.write(b)
        if also is not None:
            also.committed = True
    except StoreError as exc:
        # The message is with the broker; unrecorded, it is sent again after a restart (a held
        # report keeps it, and the commit is retried with the report: mission/handover.py).
        lost = [f"dispatch of {[t.task for _, ts, _ in items for t in ts]}"] if items else []
        if also is not None:
            lost.append(also.what)
        log.error("%s not recorded in mission %r: %s", " and ".join(lost) or "nothing", mission_id, exc)


def mission_states(rt: MissionRuntime) -> dict[str, TaskState]:
    """Every dispatched-level task of the mission → its state."""
    out: dict[str, TaskState] = {}
    for vv in rt.vehicles.values():
        for t in vv.tasks:
            out[t.task] = vv.states[t.task]
    return out


def done(rt: MissionRuntime, iri: str, states: Mapping[str, TaskState], depth: int = 0) -> bool:
    """Whether action ``iri`` counts as done for what depends on it: COMPLETED (a high-level action
    sent as steps: every step COMPLETED; a step of an action sent whole: the action COMPLETED);
    or a copy of it (reassignment) done; or withdrawn by an edit (a replaced action: its revisions
    done; a skipped one: nothing to wait for); a step, when the action it belongs to was copied
    or withdrawn and that is done."""
    if depth > 64:  # a malformed chain of changes: treat as not done rather than recurse forever
        return False
    node = URIRef(iri)
    P = vocab.PROV
    plan = rt.plan
    if (node, P.wasInvalidatedBy, None) in plan:
        revisions = [str(r) for r in plan.subjects(P.wasRevisionOf, node)]
        return all(done(rt, r, states, depth + 1) for r in revisions)
    if any(done(rt, str(c), states, depth + 1) for c in plan.subjects(P.wasDerivedFrom, node)):
        return True
    parent = plan.value(node, vocab.parentAction)
    if (
        parent is not None
        and ((None, P.wasDerivedFrom, parent) in plan or (parent, P.wasInvalidatedBy, None) in plan)
        and done(rt, str(parent), states, depth + 1)
    ):
        return True
    return _done_by_state(rt, iri, parent, states)


def _done_by_state(rt: MissionRuntime, iri: str, parent: object, states: Mapping[str, TaskState]) -> bool:
    """``done`` for an action no change touched: by its own state, its steps' or its parent's."""
    if iri in states:
        return states[iri] is TaskState.COMPLETED
    steps = [str(a) for a in rt.plan.subjects(vocab.parentAction, URIRef(iri))]
    sent = [states[a] for a in steps if a in states]
    if sent:
        return all(s is TaskState.COMPLETED for s in sent)
    if parent is not None and str(parent) in states:
        return states[str(parent)] is TaskState.COMPLETED
    return False


def dependencies(rt: MissionRuntime, task: Task) -> set[str]:
    """The mtrr:dependsOn targets of ``task`` and of the action it is a step of."""
    node = URIRef(task.task)
    deps = {str(d) for d in rt.plan.objects(node, vocab.dependsOn)}
    parent = task.params.get("parent")
    if isinstance(parent, str):
        deps |= {str(d) for d in rt.plan.objects(URIRef(parent), vocab.dependsOn)}
    return deps


def waits_for(rt: MissionRuntime, task: Task, states: dict[str, TaskState] | None = None) -> tuple[str, ...]:
    """The dependencies of ``task`` not yet done (``states``: the mission's, when computed)."""
    deps = dependencies(rt, task)
    if not deps:
        return ()
    states = states if states is not None else mission_states(rt)
    return tuple(sorted(d for d in deps if not done(rt, d, states)))


def touched(rt: MissionRuntime, task: Task) -> set[str]:
    """The actions whose "done" may have changed when ``task`` completed: it, the action it is a
    step of, what either was copied or revised from (transitively), and their steps."""
    P = vocab.PROV
    out = {task.task}
    parent = task.params.get("parent")
    if isinstance(parent, str):
        out.add(parent)
    frontier = list(out)
    while frontier:
        node = URIRef(frontier.pop())
        for prop in (P.wasDerivedFrom, P.wasRevisionOf):
            for original in rt.plan.objects(node, prop):
                if str(original) not in out:
                    out.add(str(original))
                    frontier.append(str(original))
    for high in list(out):
        out.update(str(a) for a in rt.plan.subjects(vocab.parentAction, URIRef(high)))
    return out


def release_waiting(ports: Ports, rt: MissionRuntime, touched: set[str] | None = None) -> None:
    """Dispatch the held-back tasks whose dependencies are now done: those waiting for one of
    ``touched`` (every held task when None), the mission's states computed once; a held task no
    longer pending is forgotten."""
    held: list[VirtualVehicle] = []
    states: dict[str, TaskState] | None = None
    for task, (vehicle_iri, deps) in list(rt.waiting.items()):
        if touched is not None and touched.isdisjoint(deps):
            continue
        vv = rt.vehicles[vehicle_iri]
        cur = vv.pending_dispatch()
        if cur is None or cur.task != task:
            del rt.waiting[task]  # withdrawn, or its plan ended
            continue
        states = states if states is not None else mission_states(rt)
        if not waits_for(rt, cur, states):
            held.append(vv)
    if held:
        dispatch(ports, rt, held)


def units(rt: MissionRuntime, vv: VirtualVehicle) -> list[tuple[str, tuple[str, ...]]]:
    """The work ``vv`` left undone, as ``(high-level action, undone steps)`` in its order. For a
    vehicle that received high-level actions, the steps are the action's decomposition in the plan."""
    grouped: dict[str, list[str]] = {}
    for t in vv.tasks:
        if vv.states[t.task] is TaskState.COMPLETED:
            continue
        parent = t.params.get("parent")
        if isinstance(parent, str) and t.level == "low":
            grouped.setdefault(parent, []).append(t.task)
        else:
            grouped.setdefault(t.task, [])
    out: list[tuple[str, tuple[str, ...]]] = []
    for high, steps in grouped.items():
        if not steps:
            kids = [
                a
                for a in rt.plan.subjects(vocab.parentAction, URIRef(high))
                if (a, vocab.PROV.wasInvalidatedBy, None) not in rt.plan
            ]
            kids.sort(key=lambda a: sequence_key(rt.plan.value(a, vocab.sequence)))
            steps = [str(a) for a in kids]
        out.append((high, tuple(steps)))
    return out
