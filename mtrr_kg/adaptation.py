"""Changes of a running mission's plan: reassignments (mission-level adaptation) and operator edits.

A change is computed here as data, from the mission's current plan graph, and applied by the manager:
the triples it takes out of and puts into the plan, the actions it creates, and its provenance. Nothing
here writes, publishes or keeps state.

How a change is written into the plan (docs/adaptation.md):

* The plan as submitted is never rewritten. A change *adds* actions, each ``prov:wasGeneratedBy`` the
  change node (an ``mtrr:Reassignment`` or ``mtrr:PlanEdit``, a ``prov:Activity``), and *withdraws*
  actions by ``prov:wasInvalidatedBy`` (the dispatch query leaves those out). The only values it
  replaces are the ``mtrr:sequence`` numbers of the actions an insert moves down.
* A reassignment copies each remaining high-level action of the vehicle that failed (its undone steps
  too, when the new vehicle needs the decomposition) to the new vehicle, after that vehicle's own
  actions; each copy ``prov:wasDerivedFrom`` the action it takes over, and the original keeps its
  record (FAILED, ABORTED or SKIPPED by the vehicle that had it). A copy is named after its original
  and its new vehicle (``…/a3`` → ``…/a3-copy-NTNU``, then ``…/a3-copy-NTNU-2`` if taken) and labelled
  ``rdfs:label "copy of a3"``, so that every listing can say what it is (:func:`copy_label`).
* An insert adds the operator's actions after a given high-level action of one vehicle; a replace
  withdraws one and inserts its revision (``prov:wasRevisionOf``); a skip withdraws one.

The manager validates the plan *after* the change with the plan shapes before it applies it, so a
change can never make the running plan one the manager would have refused at start.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import datetime
from typing import Any, Literal
from urllib.parse import quote

from rdflib import BNode, Graph, URIRef
from rdflib import Literal as RdfLiteral
from rdflib.namespace import PROV, RDF, RDFS, XSD
from rdflib.term import Node

from mtrr_kg import vocab
from mtrr_kg.errors import MissionError
from mtrr_kg.model import Action, Level
from mtrr_kg.plan import parse_action

__all__ = [
    "EDIT_KINDS",
    "PlanChange",
    "apply_to_graph",
    "copy_label",
    "edit_change",
    "from_ntriples",
    "reassignment_change",
    "sequence_key",
    "to_ntriples",
]

Triple = tuple[Node, Node, Node]
EditKind = Literal["insert", "replace", "skip"]
EDIT_KINDS: tuple[str, ...] = ("insert", "replace", "skip")

#: Properties of an action that a copy does not take over: they say who does it, when, and from where
#: (and its label: a copy gets its own, "copy of …").
_NOT_COPIED = {vocab.assignedTo, vocab.sequence, vocab.parentAction, PROV.wasGeneratedBy, PROV.wasDerivedFrom}
_NOT_COPIED |= {PROV.wasInvalidatedBy, PROV.wasRevisionOf, RDFS.label}


@dataclass(frozen=True)
class PlanChange:
    """One change of a mission's plan, ready to apply.

    ``removed``/``added`` are triples of the mission graph; ``actions`` the actions it creates (as the
    plan parser reads them from the changed plan); ``withdrawn`` the action IRIs it invalidates;
    ``detail`` what the history and the operator's notification say about it.
    """

    mission_id: str
    number: int
    kind: Literal["reassign", "edit"]
    agent: Literal["manager", "operator"]
    node: URIRef
    time: datetime
    removed: tuple[Triple, ...]
    added: tuple[Triple, ...]
    actions: tuple[Action, ...] = ()
    withdrawn: tuple[str, ...] = ()
    detail: Mapping[str, Any] = field(default_factory=dict)

    def changed(self, plan: Graph) -> Graph:
        """A copy of ``plan`` with this change applied."""
        out = Graph()
        for triple in plan:
            out.add(triple)
        apply_to_graph(out, self.removed, self.added)
        return out


def apply_to_graph(plan: Graph, removed: Iterable[Triple], added: Iterable[Triple]) -> None:
    """Apply a change's triples to an rdflib graph (removals first)."""
    for triple in removed:
        plan.remove(triple)
    for triple in added:
        plan.add(triple)


def to_ntriples(triples: Iterable[Triple]) -> str:
    """N-Triples text of ``triples`` (how the history keeps a change), in a stable order."""
    g = Graph()
    for triple in triples:
        g.add(triple)
    return "".join(sorted(g.serialize(format="nt").splitlines(keepends=True)))


def from_ntriples(text: str) -> list[Triple]:
    """The triples of N-Triples ``text`` (a recorded change)."""
    if not text.strip():
        return []
    g = Graph()
    g.parse(data=text, format="nt")
    return list(g)


def change_node(mission_id: str, number: int) -> URIRef:
    """The IRI of change ``number`` of a mission (deterministic: a replay names it the same)."""
    return vocab.data_iri("change", mission_id, str(number))


def _copy_iri(mission_id: str, number: int, index: int) -> URIRef:
    return vocab.data_iri("change", mission_id, str(number), "action", str(index))


#: Longest copy IRI made from its original's (the history's IRI column holds 500 characters).
_MAX_COPY_IRI = 500


def local_name(iri: str) -> str:
    """The last segment of an IRI (after ``#`` or the last ``/``): ``…/fig4/porto1-h1`` → ``porto1-h1``."""
    return iri.rsplit("#", 1)[-1].rsplit("/", 1)[-1] or iri


def copy_label(original: str) -> str:
    """What a listing says of a copy of ``original``: ``copy of porto1-h1``."""
    return f"copy of {local_name(original)}"


def _readable_copy_iri(original: URIRef, codename: str, taken: set[URIRef], plan: Graph) -> URIRef | None:
    """``<original>-copy-<codename>`` (``-2``, ``-3``… when that name is already used in the plan or by
    this change); None when the original's IRI is too long to extend."""
    base = f"{original}-copy-{quote(codename, safe='-._~')}"
    for n in range(1, 1000):
        candidate = URIRef(base if n == 1 else f"{base}-{n}")
        if len(candidate) > _MAX_COPY_IRI:
            return None
        used = (candidate, None, None) in plan or (None, None, candidate) in plan
        if not used and candidate not in taken:
            return candidate
    return None


def _max_sequence(plan: Graph, vehicle: URIRef, level_class: URIRef) -> int:
    seqs = [
        int(s.toPython())
        for a in plan.subjects(vocab.assignedTo, vehicle)
        if (a, RDF.type, level_class) in plan
        for s in plan.objects(a, vocab.sequence)
        if isinstance(s, RdfLiteral)
    ]
    return max(seqs, default=0)


def _plan_node(plan: Graph, mission_iri: str) -> Node:
    node = plan.value(URIRef(mission_iri), vocab.hasPlan)
    if node is None:
        raise MissionError(f"mission {mission_iri}: the stored plan has no mtrr:hasPlan")
    return node


def _provenance(
    plan_change: URIRef,
    cls: URIRef,
    mission_iri: str,
    number: int,
    agent: str,
    time: datetime,
    reason: str,
    trigger: str | None,
    to_vehicle: str,
) -> list[Triple]:
    triples: list[Triple] = [
        (plan_change, RDF.type, cls),
        (plan_change, vocab.changeOf, URIRef(mission_iri)),
        (plan_change, vocab.changeNumber, RdfLiteral(number)),
        (
            plan_change,
            PROV.wasAssociatedWith,
            vocab.ManagerAgent if agent == "manager" else vocab.OperatorAgent,
        ),
        (plan_change, PROV.startedAtTime, RdfLiteral(time.isoformat(), datatype=XSD.dateTime)),
        (plan_change, vocab.reason, RdfLiteral(reason)),
        (plan_change, vocab.toVehicle, URIRef(to_vehicle)),
    ]
    if trigger is not None:
        triples.append((plan_change, PROV.used, URIRef(trigger)))
    return triples


def _new_actions(plan: Graph, added: Sequence[Triple], iris: Iterable[URIRef]) -> tuple[Action, ...]:
    """The created actions as the parser reads them from the changed plan (so the history records
    exactly what the dispatch query will send)."""
    changed = Graph()
    for triple in plan:
        changed.add(triple)
    for triple in added:
        changed.add(triple)
    return tuple(parse_action(changed, iri) for iri in iris)


def reassignment_change(
    plan: Graph,
    *,
    mission_id: str,
    mission_iri: str,
    number: int,
    source: str,
    target: str,
    level: Level,
    units: Sequence[tuple[str, Sequence[str]]],
    agent: Literal["manager", "operator"],
    policy: str,
    time: datetime,
    reason: str,
    trigger: str | None = None,
    target_codename: str | None = None,
) -> PlanChange:
    """Copy remaining work of vehicle ``source`` to vehicle ``target``.

    ``units`` are ``(high-level action, undone low-level steps)`` pairs in the order the source had
    them; ``level`` is the level ``target`` receives: ``high`` copies each high-level action alone (the
    target plans onboard), ``low`` copies it with its undone steps (the target needs the
    decomposition). Copies go after the target's own actions, in the same order, each named after
    its original and ``target_codename`` (default: the target IRI's last segment) and labelled.
    """
    node = change_node(mission_id, number)
    plan_node = _plan_node(plan, mission_iri)
    vehicle = URIRef(target)
    next_high = _max_sequence(plan, vehicle, vocab.HighLevelAction)
    next_low = _max_sequence(plan, vehicle, vocab.LowLevelAction)
    added: list[Triple] = _provenance(
        node, vocab.Reassignment, mission_iri, number, agent, time, reason, trigger, target
    )
    added += [(node, vocab.fromVehicle, URIRef(source)), (node, vocab.adaptationPolicy, RdfLiteral(policy))]
    created: list[URIRef] = []
    copies: dict[str, str] = {}

    codename = target_codename or local_name(target)

    def copy(original: URIRef, seq: int, parent: URIRef | None) -> URIRef:
        readable = _readable_copy_iri(original, codename, set(created), plan)
        new = readable if readable is not None else _copy_iri(mission_id, number, len(created) + 1)
        created.append(new)
        copies[str(original)] = str(new)
        for p, o in plan.predicate_objects(original):
            if p not in _NOT_COPIED:
                added.append((new, p, o))
        added.extend(
            [
                (new, RDFS.label, RdfLiteral(copy_label(str(original)))),
                (plan_node, vocab.hasAction, new),
                (new, vocab.assignedTo, vehicle),
                (new, vocab.sequence, RdfLiteral(seq)),
                (new, PROV.wasGeneratedBy, node),
                (new, PROV.wasDerivedFrom, original),
            ]
        )
        if parent is not None:
            added.append((new, vocab.parentAction, parent))
        return new

    for high, steps in units:
        next_high += 1
        parent = copy(URIRef(high), next_high, None)
        if level == "low":
            for step in steps:
                next_low += 1
                copy(URIRef(step), next_low, parent)
    detail = {
        "from": source,
        "to": target,
        "level": level,
        "policy": policy,
        "reason": reason,
        "trigger": trigger,
        "copies": copies,
        "labels": {c: copy_label(o) for o, c in copies.items()},  # copy → "copy of …"
    }
    return PlanChange(
        mission_id,
        number,
        "reassign",
        agent,
        node,
        time,
        (),
        tuple(added),
        _new_actions(plan, added, created),
        (),
        detail,
    )


def edit_change(
    plan: Graph,
    *,
    mission_id: str,
    mission_iri: str,
    number: int,
    vehicle: str,
    kind: EditKind,
    time: datetime,
    target: str | None = None,
    after: str | None = None,
    insert: Graph | None = None,
    reason: str = "operator edit",
) -> PlanChange:
    """An operator's edit of one vehicle's plan.

    ``skip`` withdraws high-level action ``target`` (and its steps). ``insert`` adds the high-level
    actions of ``insert`` (with their low-level steps, as in a plan) after high-level action ``after``
    of the vehicle, or after its last one when ``after`` is None; the actions after the insertion point
    move down. ``replace`` withdraws ``target`` and inserts in its place, each new high-level action a
    ``prov:wasRevisionOf`` it. Raises :class:`MissionError` naming the action when the edit cannot be
    formed (unknown action, another vehicle's, nothing to insert); the shapes judge the rest.
    """
    if kind not in EDIT_KINDS:
        raise MissionError(f"unknown edit {kind!r} (known: {', '.join(EDIT_KINDS)})")
    node = change_node(mission_id, number)
    edit = _Edit(plan, _plan_node(plan, mission_iri), mission_id, vehicle, node)
    added = _provenance(node, vocab.PlanEdit, mission_iri, number, "operator", time, reason, None, vehicle)
    added.append((node, vocab.editKind, RdfLiteral(kind)))
    removed: list[Triple] = []
    withdrawn: list[str] = []
    if kind in ("skip", "replace"):
        if target is None:
            raise MissionError(f"a {kind} edit names the action it {kind}s")
        old = edit.high_action(target, "action")
        for a in [old, *plan.subjects(vocab.parentAction, old)]:
            added.append((a, PROV.wasInvalidatedBy, node))
            withdrawn.append(str(a))
    created: list[URIRef] = []
    if kind in ("insert", "replace"):
        if insert is None:
            raise MissionError(f"an {kind} edit needs the actions to insert (Turtle)")
        if kind == "replace":
            assert target is not None
            anchor_seq = _sequence(plan, URIRef(target))
        elif after is not None:
            anchor_seq = _sequence(plan, edit.high_action(after, "--after action"))
        else:
            anchor_seq = _max_sequence(plan, edit.veh, vocab.HighLevelAction)
        highs, lows = edit.insert(insert, number, anchor_seq, added, removed)
        if kind == "replace":
            for h in highs:
                added.append((h, PROV.wasRevisionOf, URIRef(str(target))))
        created = [URIRef(str(a)) for a in [*highs, *lows]]
    detail = {
        "vehicle": vehicle,
        "edit": kind,
        "target": target,
        "after": after,
        "inserted": [str(a) for a in created],
        "withdrawn": withdrawn,
        "reason": reason,
    }
    return PlanChange(
        mission_id,
        number,
        "edit",
        "operator",
        node,
        time,
        tuple(removed),
        tuple(added),
        _new_actions(_removed(plan, removed), added, created),
        tuple(withdrawn),
        detail,
    )


@dataclass(frozen=True)
class _Edit:
    """One operator edit of one vehicle's plan, being formed: ``node`` is the change's node."""

    plan: Graph
    plan_node: Node
    mission_id: str
    vehicle: str
    node: URIRef

    @property
    def veh(self) -> URIRef:
        return URIRef(self.vehicle)

    def high_action(self, iri: str, what: str) -> URIRef:
        """Action ``iri`` of the plan, high-level, the vehicle's and still standing; MissionError
        naming it (as ``what``) otherwise."""
        a, plan = URIRef(iri), self.plan
        if (self.plan_node, vocab.hasAction, a) not in plan:
            raise MissionError(f"{what} {iri} is not an action of mission {self.mission_id!r}")
        if (a, RDF.type, vocab.HighLevelAction) not in plan:
            raise MissionError(f"{what} {iri} is a low-level action: edits name high-level actions")
        if (a, vocab.assignedTo, self.veh) not in plan:
            raise MissionError(f"{what} {iri} is not assigned to {self.vehicle}")
        if (a, PROV.wasInvalidatedBy, None) in plan:
            raise MissionError(f"{what} {iri} was already withdrawn by an earlier change")
        return a

    def insert(
        self, insert: Graph, number: int, anchor_seq: int, added: list[Triple], removed: list[Triple]
    ) -> tuple[list[Node], list[Node]]:
        """Add to ``added`` (and ``removed``) the triples that insert the actions of ``insert`` after
        sequence number ``anchor_seq`` of the vehicle; return the new high- and low-level actions."""
        plan, veh = self.plan, self.veh
        triples, highs, lows = _insertion(insert, self.mission_id, number, self.vehicle)
        known = set(plan.subjects(RDF.type, None))
        clash = sorted(str(a) for a in [*highs, *lows] if a in known)
        if clash:
            raise MissionError(
                f"action {clash[0]} is already in mission {self.mission_id!r}: new actions need new IRIs"
            )
        self._move_down(anchor_seq, len(highs), added, removed)
        next_low = _max_sequence(plan, veh, vocab.LowLevelAction)
        renumber: dict[Node, int] = {h: anchor_seq + i + 1 for i, h in enumerate(highs)}
        for low in lows:
            next_low += 1
            renumber[low] = next_low
        for s, p, o in triples:
            if p == vocab.sequence and s in renumber:
                continue
            added.append((s, p, o))
        for a, seq in renumber.items():
            added.append((a, vocab.sequence, RdfLiteral(seq)))
            added.append((a, PROV.wasGeneratedBy, self.node))
            added.append((self.plan_node, vocab.hasAction, a))
            if (a, vocab.assignedTo, None) not in insert:
                added.append((a, vocab.assignedTo, veh))
        return highs, lows

    def _move_down(self, anchor_seq: int, by: int, added: list[Triple], removed: list[Triple]) -> None:
        """Move the vehicle's high-level actions after ``anchor_seq`` down by ``by`` (withdrawn ones
        too, so sequence numbers stay unique per vehicle and level, as the shapes require)."""
        plan = self.plan
        for a in list(plan.subjects(vocab.assignedTo, self.veh)):
            if (a, RDF.type, vocab.HighLevelAction) not in plan:
                continue
            seq = _sequence(plan, URIRef(str(a)))
            if seq > anchor_seq:
                removed.append((a, vocab.sequence, RdfLiteral(seq)))
                added.append((a, vocab.sequence, RdfLiteral(seq + by)))


def _removed(plan: Graph, removed: Sequence[Triple]) -> Graph:
    out = Graph()
    for triple in plan:
        out.add(triple)
    for triple in removed:
        out.remove(triple)
    return out


def _sequence(plan: Graph, action: URIRef) -> int:
    value = plan.value(action, vocab.sequence)
    if not isinstance(value, RdfLiteral):
        raise MissionError(f"action {action} has no mtrr:sequence")
    return int(value.toPython())


def _insertion(
    insert: Graph, mission_id: str, number: int, vehicle: str
) -> tuple[list[Triple], list[Node], list[Node]]:
    """The inserted actions' triples (blank nodes named in the change's scope), and their high- and
    low-level actions, each in the order of their own ``mtrr:sequence`` (then IRI)."""
    names: dict[BNode, URIRef] = {}

    def name(term: Node) -> Node:
        if isinstance(term, BNode):
            if term not in names:
                names[term] = vocab.data_iri("change", mission_id, str(number), "node", str(len(names) + 1))
            return names[term]
        return term

    triples = [(name(s), p, name(o)) for s, p, o in insert]
    g = Graph()
    for triple in triples:
        g.add(triple)

    def ordered(cls: URIRef) -> list[Node]:
        nodes = list(g.subjects(RDF.type, cls))
        return sorted(nodes, key=lambda a: (sequence_key(g.value(a, vocab.sequence)), str(a)))

    highs, lows = ordered(vocab.HighLevelAction), ordered(vocab.LowLevelAction)
    if not highs:
        raise MissionError("the actions to insert hold no mtrr:HighLevelAction")
    _check_insertion(g, triples, highs, lows, set(names.values()), vehicle)
    return triples, highs, lows


def _check_insertion(
    g: Graph, triples: list[Triple], highs: list[Node], lows: list[Node], blanks: set[URIRef], vehicle: str
) -> None:
    """MissionError unless the inserted triples describe only the new actions (and their own blank
    nodes, ``blanks``), write no provenance, assign nothing to another vehicle, and every low-level
    action is a step of an inserted high-level one."""
    # An insert adds actions: it may describe only them and their own (blank) nodes, never change
    # what the plan holds already, nor write the provenance the manager writes.
    own = set(highs) | set(lows) | blanks
    for s_, p_, _o in triples:
        if s_ not in own:
            raise MissionError(
                f"the actions to insert also say something about {s_}: an insert describes only new "
                "actions (and their geometry)"
            )
        if str(p_).startswith(str(PROV)):
            raise MissionError(f"the actions to insert use {p_}: provenance is the manager's to write")
    for a in [*highs, *lows]:
        assignee = g.value(a, vocab.assignedTo)
        if assignee is not None and str(assignee) != vehicle:
            raise MissionError(f"inserted action {a} is assigned to {assignee}, not to {vehicle}")
    for low in lows:
        parent = g.value(low, vocab.parentAction)
        if parent not in highs:
            raise MissionError(
                f"inserted low-level action {low} is not a step of an inserted high-level action"
            )


def sequence_key(term: Node | None) -> int:
    """An integer literal's value, 0 for anything else: the sort key of ``mtrr:sequence`` values."""
    try:
        return int(term.toPython()) if isinstance(term, RdfLiteral) else 0
    except (TypeError, ValueError):
        return 0
