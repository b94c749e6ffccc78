"""The virtual vehicle: the manager's plan controller for one physical vehicle.

As in the seed MTRR (section 4.1 of the reference paper), the dispatcher only ever asks a virtual
vehicle for its next task; whether that is a high-level action (the vehicle plans onboard) or a
low-level one (a legacy vehicle) was decided when the virtual vehicle was built, by the dispatch query
``queries/dispatch/vehicle-plans.rq`` over the graph. Nothing here names a vehicle or a vehicle type.

A virtual vehicle is a pure state machine: it never blocks, publishes or stores; the manager does.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from rdflib import Graph, Literal, URIRef
from rdflib.term import Node

from mtrr_kg import vocab
from mtrr_kg.model import Level, Task, TaskState, Vehicle
from mtrr_kg.queries import run_select
from mtrr_kg.store.base import GraphStore

_FINAL = {TaskState.COMPLETED, TaskState.FAILED, TaskState.ABORTED, TaskState.SKIPPED}


class PlanState:
    """Outcome of a vehicle plan (all string constants, stored as such in history)."""

    ACTIVE = "ACTIVE"
    COMPLETED = "COMPLETED"
    FAILED = "FAILED"
    ABORTED = "ABORTED"


@dataclass
class VirtualVehicle:
    """The tasks one vehicle receives in one mission, in dispatch order, and where it is in them.

    ``cursor`` is the index of the current task: the one dispatched (``dispatched`` True) or about to
    be. A task is *current* until it is final; ``advance()`` moves on after a COMPLETED.
    """

    mission_id: str
    vehicle: Vehicle
    level: Level
    tasks: list[Task]
    states: dict[str, TaskState] = field(default_factory=dict)
    cursor: int = 0
    dispatched: bool = False
    plan_state: str = PlanState.ACTIVE

    def __post_init__(self) -> None:
        for t in self.tasks:
            self.states.setdefault(t.task, TaskState.PENDING)

    @property
    def codename(self) -> str:
        return self.vehicle.codename

    @property
    def finished(self) -> bool:
        """The vehicle plan is over: completed, failed or aborted."""
        return self.plan_state != PlanState.ACTIVE

    def current(self) -> Task | None:
        """The task the vehicle is (or is about to be) working on, or None when the plan is over."""
        if self.finished or self.cursor >= len(self.tasks):
            return None
        return self.tasks[self.cursor]

    def task(self, task_id: str) -> Task | None:
        for t in self.tasks:
            if t.task == task_id:
                return t
        return None

    def pending_dispatch(self) -> Task | None:
        """The current task if it still has to be sent to the vehicle."""
        cur = self.current()
        return cur if cur is not None and not self.dispatched else None

    def mark_dispatched(self) -> Task:
        cur = self.current()
        if cur is None or self.dispatched:
            raise RuntimeError(f"{self.codename}: nothing to dispatch")
        self.dispatched = True
        self.states[cur.task] = TaskState.DISPATCHED
        return cur

    def complete_current(self) -> Task | None:
        """Mark the current task COMPLETED and move to the next; returns the next task (to dispatch)
        or None when the plan is completed."""
        cur = self.current()
        if cur is None:
            return None
        self.states[cur.task] = TaskState.COMPLETED
        self.cursor += 1
        self.dispatched = False
        if self.cursor >= len(self.tasks):
            self.plan_state = PlanState.COMPLETED
            return None
        return self.tasks[self.cursor]

    def end(self, outcome: str, task_state: TaskState) -> list[Task]:
        """End the plan (FAILED or ABORTED): the current task takes ``task_state``, the remaining ones
        are SKIPPED. Returns the tasks that were not done (current included), e.g. for reassignment."""
        undone = [t for t in self.tasks[self.cursor :] if self.states[t.task] not in _FINAL]
        cur = self.current()
        if cur is not None:
            self.states[cur.task] = task_state
        for t in self.tasks[self.cursor + 1 :]:
            if self.states[t.task] not in _FINAL:
                self.states[t.task] = TaskState.SKIPPED
        self.plan_state = outcome
        return undone

    def replan(self, tasks: list[Task]) -> None:
        """Take a new task list (after a plan change) and keep every known task's state.

        A plan that ended FAILED or ABORTED stays ended. Otherwise the current task becomes the first
        one not final; the plan is ACTIVE again when one remains (a vehicle that had completed its plan
        and receives reassigned or inserted tasks), else COMPLETED.
        """
        self.tasks = tasks
        for t in tasks:
            self.states.setdefault(t.task, TaskState.PENDING)
        if self.plan_state in (PlanState.FAILED, PlanState.ABORTED):
            return
        self.cursor = next((i for i, t in enumerate(tasks) if not self.states[t.task].is_final), len(tasks))
        self.plan_state = PlanState.ACTIVE if self.cursor < len(tasks) else PlanState.COMPLETED
        cur = self.current()
        self.dispatched = cur is not None and self.states[cur.task] in (
            TaskState.DISPATCHED,
            TaskState.RUNNING,
        )

    def restore(self, states: Mapping[str, TaskState], dispatched: Iterable[str]) -> None:
        """Rebuild the position from persisted task states and dispatched task ids (after a restart)."""
        sent = set(dispatched)
        for t in self.tasks:
            if t.task in states:
                self.states[t.task] = states[t.task]
        self.cursor = 0
        while self.cursor < len(self.tasks) and self.states[self.tasks[self.cursor].task] in _FINAL:
            if self.states[self.tasks[self.cursor].task] in (TaskState.FAILED, TaskState.ABORTED):
                self.plan_state = (
                    PlanState.FAILED
                    if self.states[self.tasks[self.cursor].task] is TaskState.FAILED
                    else PlanState.ABORTED
                )
                return
            self.cursor += 1
        if self.cursor >= len(self.tasks):
            self.plan_state = PlanState.COMPLETED
            return
        self.dispatched = self.tasks[self.cursor].task in sent


def _float(term: Node | None) -> float | None:
    return float(term.toPython()) if isinstance(term, Literal) else None


def build_virtual_vehicles(
    graph: GraphStore, mission_id: str, vehicles: Mapping[str, Vehicle]
) -> dict[str, VirtualVehicle]:
    """One virtual vehicle per vehicle assigned to the stored mission, keyed by vehicle IRI.

    Which tasks, in which order and at which level is the answer of the dispatch query over the
    mission and fleet graphs; ``vehicles`` (IRI → record) supplies codenames. A vehicle with no
    dispatchable task gets an empty, already-completed plan.
    """
    rows = run_select(
        graph,
        "dispatch/vehicle-plans",
        missionGraph=vocab.mission_graph(mission_id),
        fleetGraph=vocab.FLEET_GRAPH,
    )
    plans: dict[str, list[Task]] = {iri: [] for iri in vehicles}
    levels: dict[str, Level] = {}
    for row in rows:
        iri = str(row["vehicle"])
        if iri not in plans:
            continue
        level: Level = "high" if str(row["level"]) == "high" else "low"
        levels[iri] = level
        params: dict[str, object] = {}
        if "wkt" in row:
            params["target"] = str(row["wkt"])
        for name in ("speed", "depth", "altitude", "duration"):
            value = _float(row.get(name))
            if value is not None:
                params[name] = value
        if "parent" in row:
            params["parent"] = str(row["parent"])
        type_iri = str(row["type"])
        plans[iri].append(
            Task(
                mission_id=mission_id,
                task=str(row["action"]),
                type=type_iri.rsplit("#", 1)[-1] if "#" in type_iri else type_iri,
                level=level,
                seq=len(plans[iri]) + 1,
                params=params,
            )
        )
    result: dict[str, VirtualVehicle] = {}
    for iri, tasks in plans.items():
        vv = VirtualVehicle(
            mission_id=mission_id,
            vehicle=vehicles[iri],
            # A vehicle with no dispatchable task gets no level from the query; it receives nothing.
            level=levels.get(iri, "low"),
            tasks=tasks,
        )
        if not tasks:
            vv.plan_state = PlanState.COMPLETED
        result[iri] = vv
    return result


def plan_virtual_vehicles(
    mission_id: str, plan: Graph, vehicles: Mapping[str, Vehicle], planners: Iterable[str]
) -> dict[str, VirtualVehicle] | None:
    """What :func:`build_virtual_vehicles` answers, read from the stored plan in memory (``plan``:
    the mission graph's triples; ``planners``: the vehicles whose fleet description has
    ``mtrr:OnboardPlanning`` or ``mtrr:PlanningVehicle``), in one pass per property instead of the
    dispatch query over the store (0.9 s of a 10,000-action start).

    Returns None when the plan is not one the shapes accept (a property with two values, a
    sequence that is no integer, two tasks in the same place of a vehicle's order): the dispatch
    query, whose answer is then the reference, must decide it.
    """
    one = _single_values(plan)
    if one is None:
        return None
    planning = set(planners)
    assigned = {str(v) for v in plan.objects(None, vocab.assignedVehicle)}
    withdrawn = set(plan.subjects(vocab.PROV.wasInvalidatedBy, None))
    rows: dict[str, list[tuple[int, int, Task]]] = {iri: [] for iri in vehicles}
    for action, vehicle in one[vocab.assignedTo].items():
        iri = str(vehicle)
        if iri not in rows or iri not in assigned or action in withdrawn:
            continue
        row = _row(mission_id, action, one, iri in planning, plan)
        if row is False:
            return None
        if isinstance(row, tuple):
            rows[iri].append(row)
    result: dict[str, VirtualVehicle] = {}
    for iri, found in rows.items():
        found.sort(key=lambda r: (r[0], r[1]))
        if any(a[:2] == b[:2] for a, b in itertools.pairwise(found)):
            return None  # the query's order would be the store's
        tasks = [replace_seq(t, i + 1) for i, (_, _, t) in enumerate(found)]
        level: Level = ("high" if iri in planning else "low") if tasks else "low"
        vv = VirtualVehicle(mission_id=mission_id, vehicle=vehicles[iri], level=level, tasks=tasks)
        if not tasks:
            vv.plan_state = PlanState.COMPLETED
        result[iri] = vv
    return result


_SINGLE = (
    vocab.assignedTo,
    vocab.sequence,
    vocab.taskType,
    vocab.parentAction,
    vocab.target,
    vocab.GEO.asWKT,
    vocab.speed,
    vocab.depth,
    vocab.altitude,
    vocab.duration,
)


def _single_values(plan: Graph) -> dict[URIRef, dict[Node, Node]] | None:
    """Property → subject → its one value, for the properties the dispatch reads; None when some
    subject has two values of one."""
    out: dict[URIRef, dict[Node, Node]] = {}
    for prop in _SINGLE:
        values: dict[Node, Node] = {}
        for s, o in plan.subject_objects(prop):
            if values.setdefault(s, o) != o:
                return None
        out[prop] = values
    return out


def _int(term: Node | None) -> int | None:
    if not isinstance(term, Literal) or term.datatype != vocab.XSD.integer:
        return None
    value = term.toPython()
    return value if isinstance(value, int) and not isinstance(value, bool) else None


def _row(
    mission_id: str, action: Node, one: Mapping[URIRef, Mapping[Node, Node]], planner: bool, plan: Graph
) -> tuple[int, int, Task] | bool | None:
    """The action's place (parent sequence, sequence) and task, None when the vehicle does not
    receive it, False when only the query can say."""
    level = vocab.HighLevelAction if planner else vocab.LowLevelAction
    kind = one[vocab.taskType].get(action)
    seq_term = one[vocab.sequence].get(action)
    if (action, vocab.RDF.type, level) not in plan or kind is None or seq_term is None:
        return None
    parent = one[vocab.parentAction].get(action) if not planner else None
    parent_seq_term = one[vocab.sequence].get(parent) if parent is not None else None
    if not planner and parent_seq_term is None:
        return None  # a step without a parent (with a sequence) is not dispatched
    seq, parent_seq = _int(seq_term), 0 if planner else _int(parent_seq_term)
    if seq is None or parent_seq is None:
        return False
    params: dict[str, object] = {}
    geometry = one[vocab.target].get(action)
    wkt = one[vocab.GEO.asWKT].get(geometry) if geometry is not None else None
    if wkt is not None:
        params["target"] = str(wkt)
    for name, prop in (
        ("speed", vocab.speed),
        ("depth", vocab.depth),
        ("altitude", vocab.altitude),
        ("duration", vocab.duration),
    ):
        value = _float(one[prop].get(action))
        if value is not None:
            params[name] = value
    if parent is not None:
        params["parent"] = str(parent)
    type_iri = str(kind)
    task = Task(
        mission_id=mission_id,
        task=str(action),
        type=type_iri.rsplit("#", 1)[-1] if "#" in type_iri else type_iri,
        level="high" if planner else "low",
        seq=0,
        params=params,
    )
    return parent_seq, seq, task


def replace_seq(task: Task, seq: int) -> Task:
    """``task`` at place ``seq`` of its vehicle's order."""
    return dataclasses.replace(task, seq=seq)
