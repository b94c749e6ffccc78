"""Validation findings and their explanation: :class:`Problem`, :class:`ValidationReport`.

Every check (SHACL core, SHACL-SPARQL, geometry, order, preconditions) yields :class:`Result` rows,
which mirror a ``sh:ValidationResult``; :func:`report_of` explains each one in plan terms (the action,
mission or vehicle at fault) and builds the standard SHACL report graph.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass

from rdflib import BNode, Graph, Literal, URIRef
from rdflib.term import Node

from mtrr_kg import vocab as V
from mtrr_kg.plan import local_name

SH = V.SH
MTRRSH = "https://w3id.org/mtrr/shapes#"
_SH_PREFIX = "http://www.w3.org/ns/shacl#"


@dataclass(frozen=True)
class Problem:
    """One finding, in plan terms.

    Attributes:
        focus: IRI (or blank node label) of the node at fault: the action when one is involved.
        message: what is wrong, in plan terms.
        constraint: IRI of the shape or constraint that found it (``mtrrsh:…``).
        severity: ``"Violation"``, ``"Warning"`` or ``"Info"``.
        kind: ``"action"``, ``"mission"``, ``"plan"``, ``"vehicle"`` or ``"node"``.
        action: the action's IRI when the problem is about an action.
        task_type: the action's task type (local name), when known.
        vehicle: codename of the vehicle concerned, when known.
        mission_id: the mission's id, when the problem is about the mission.
        path: the property concerned (IRI), when known.
        value: the offending value, when there is one.
    """

    focus: str
    message: str
    constraint: str
    severity: str = "Violation"
    kind: str = "node"
    action: str | None = None
    task_type: str | None = None
    vehicle: str | None = None
    mission_id: str | None = None
    path: str | None = None
    value: str | None = None

    def subject(self) -> str:
        """The node described for a reader: ``action …/a1 (SURVEY, PORTO1)``, ``mission … ('fig4')``."""
        if self.kind == "action":
            details = ", ".join(x for x in (self.task_type, self.vehicle) if x)
            return f"action {self.focus}" + (f" ({details})" if details else "")
        if self.kind == "mission":
            return f"mission {self.focus}" + (f" ('{self.mission_id}')" if self.mission_id else "")
        if self.kind == "plan":
            return f"plan {self.focus}"
        if self.kind == "vehicle":
            if self.vehicle and self.message.startswith(f"vehicle {self.vehicle} "):
                return f"vehicle {self.focus}"
            return f"vehicle {self.vehicle} ({self.focus})" if self.vehicle else f"vehicle {self.focus}"
        return self.focus

    def text(self) -> str:
        """One line: subject, message and, for core constraints, the property and value."""
        extra = []
        if self.path and local_name(self.path) not in self.message:
            extra.append(f"property {curie(self.path)}")
        if self.value is not None and self.value not in self.message and self.value != self.focus:
            extra.append(f"value {self.value}")
        suffix = f" [{'; '.join(extra)}]" if extra else ""
        return f"{self.subject()}: {self.message}{suffix}"


@dataclass
class ValidationReport:
    """The outcome of a validation: conformance, explained problems, and the SHACL report graph.

    ``graph`` is a standard SHACL validation report (one ``sh:ValidationReport`` with
    ``sh:conforms`` and a ``sh:ValidationResult`` per finding, precondition findings included).
    """

    conforms: bool
    problems: list[Problem]
    graph: Graph

    def text(self) -> str:
        """A human summary: one line per problem, sorted."""
        if self.conforms:
            return "conforms: yes"
        lines = [f"conforms: no ({len(self.problems)} problem{'s' if len(self.problems) != 1 else ''})"]
        lines += [f"- {p.text()}" for p in self.problems]
        return "\n".join(lines)

    def to_json(self) -> str:
        """``{"conforms": bool, "problems": [{focus, message, constraint, …, "text"}]}`` as JSON text."""
        problems = [{**asdict(p), "text": p.text()} for p in self.problems]
        return json.dumps({"conforms": self.conforms, "problems": problems}, indent=2, ensure_ascii=False)

    def to_turtle(self) -> str:
        """The SHACL validation report graph in Turtle."""
        return self.graph.serialize(format="turtle")


@dataclass(frozen=True)
class Result:
    """One finding before explanation; mirrors the fields of a sh:ValidationResult."""

    focus: Node
    message: str
    shape: URIRef
    constraint: URIRef | None
    component: URIRef
    severity: URIRef = SH.Violation
    path: Node | None = None
    value: Node | None = None


def code_check(
    name: str, focus: Node, message: str, *, path: Node | None = None, value: Node | None = None
) -> Result:
    """A violation found by check ``name`` written in code (not a shape): ``mtrrsh:<name>`` is its
    shape, constraint and constraint component alike."""
    iri = check_iri(name)
    return Result(
        focus=focus, message=message, shape=iri, constraint=iri, component=iri, path=path, value=value
    )


def check_iri(name: str) -> URIRef:
    """The IRI of an mtrr-kg check that is code, not a shape (``mtrrsh:<name>``)."""
    return URIRef(MTRRSH + name)


def curie(iri: str) -> str:
    """``iri`` shortened with the prefixes a reader knows (``mtrr:``, ``geo:``, ``rdf:``, ``sh:``)."""
    for prefix, ns in (("mtrr", V.MTRR_NS), ("geo", str(V.GEO)), ("rdf", str(V.RDF)), ("sh", _SH_PREFIX)):
        if iri.startswith(ns):
            return f"{prefix}:{iri[len(ns) :]}"
    return f"<{iri}>"


def _problem(data: Graph, r: Result) -> Problem:
    # A SPARQL constraint on the mission reports the offending action as its value: explain the
    # action, which is what the operator has to fix.
    node = r.focus
    if r.value is not None and not is_action(data, r.focus) and is_action(data, r.value):
        node = r.value
    # A geometry is a blank node nobody can name: explain the action or mission that holds it.
    path = r.path
    if isinstance(node, BNode):
        for owner, prop in data.subject_predicates(node):
            if prop in (V.target, V.referencePoint, V.operatingArea):
                node, path = owner, prop
                break
    kind, action, task_type, vehicle, mission_id = "node", None, None, None, None
    types = set(data.objects(node, V.RDF.type))
    if is_action(data, node):
        kind, action = "action", str(node)
        tt = data.value(node, V.taskType)
        task_type = None if tt is None else local_name(str(tt))
        assignee = data.value(node, V.assignedTo)
        if assignee is not None:
            code = data.value(assignee, V.codename)
            vehicle = str(code) if code is not None else local_name(str(assignee))
    elif V.Mission in types:
        kind = "mission"
        mid = data.value(node, V.missionId)
        mission_id = None if mid is None else str(mid)
    elif V.MissionPlan in types:
        kind = "plan"
    elif types & {V.Vehicle, V.AUV, V.USV} or (node, V.codename, None) in data:
        kind = "vehicle"
        code = data.value(node, V.codename)
        vehicle = None if code is None else str(code)
    value = None
    if r.value is not None and node != r.value:
        value = str(r.value) if not isinstance(r.value, BNode) else None
    return Problem(
        focus=str(node) if not isinstance(node, BNode) else f"_:{node}",
        message=r.message,
        constraint=str(r.constraint or r.shape),
        severity=local_name(str(r.severity)),
        kind=kind,
        action=action,
        task_type=task_type,
        vehicle=vehicle,
        mission_id=mission_id,
        path=None if path is None or isinstance(path, BNode) else str(path),
        value=value,
    )


def is_action(data: Graph, node: Node) -> bool:
    """Whether ``node`` is typed as an action (any level)."""
    return any(t in (V.Action, V.HighLevelAction, V.LowLevelAction) for t in data.objects(node, V.RDF.type))


def report_of(data: Graph, results: list[Result]) -> ValidationReport:
    """The report of ``results`` on ``data``: conformance (no violation), the explained problems
    sorted by focus, constraint and message, and the SHACL report graph."""
    conforms = not any(r.severity == SH.Violation for r in results)
    graph = Graph()
    graph.bind("sh", SH)
    graph.bind("mtrr", V.MTRR)
    graph.bind("mtrrsh", MTRRSH)
    report = BNode()
    graph.add((report, V.RDF.type, SH.ValidationReport))
    graph.add((report, SH.conforms, Literal(conforms)))
    for r in results:
        node = BNode()
        graph.add((report, SH.result, node))
        graph.add((node, V.RDF.type, SH.ValidationResult))
        graph.add((node, SH.focusNode, r.focus))
        graph.add((node, SH.resultSeverity, r.severity))
        graph.add((node, SH.sourceShape, r.shape))
        graph.add((node, SH.sourceConstraintComponent, r.component))
        graph.add((node, SH.resultMessage, Literal(r.message)))
        if r.constraint is not None:
            graph.add((node, SH.sourceConstraint, r.constraint))
        if r.path is not None and not isinstance(r.path, BNode):
            graph.add((node, SH.resultPath, r.path))
        if r.value is not None:
            graph.add((node, SH.value, r.value))
    problems = sorted((_problem(data, r) for r in results), key=lambda p: (p.focus, p.constraint, p.message))
    return ValidationReport(conforms=conforms, problems=problems, graph=graph)
