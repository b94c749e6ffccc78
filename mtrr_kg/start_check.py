"""The part of a mission start that needs only its input: read it within the limits, validate it.

Reading and validating a plan is the slow part of a start (seconds for a plan at the limits), and
it needs none of the manager's state but a snapshot of the known fleet and of the preconditions.
:meth:`~mtrr_kg.manager.MissionManager.start_mission` therefore does it *before* taking the
manager's lock, so reports and keepalives go on being served meanwhile; under the lock it takes the
:class:`Precheck`'s report if the fleet and the preconditions are still those it was checked
against, and validates again otherwise (issue 14, item 6).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from rdflib import Graph
from rdflib.term import Node

from mtrr_kg.errors import InputError
from mtrr_kg.limits import LimitExceeded, Limits, check_plan_work
from mtrr_kg.plan import read_rdf
from mtrr_kg.validation import PreconditionState, ValidationReport, validate_plan

__all__ = ["Precheck", "input_size", "precheck", "read_plan_input", "read_start_input"]

Triple = tuple[Node, Node, Node]


def input_size(source: Graph | str | Path | None) -> int:
    """Bytes of a plan given as text or file (a Graph given by a library caller is not limited)."""
    if isinstance(source, str):
        return len(source.encode("utf-8", "surrogatepass"))
    if isinstance(source, Path):
        try:
            return source.stat().st_size
        except OSError:
            return 0  # read_rdf reports the missing file
    return 0


def read_plan_input(source: Graph | str | Path, what: str, limits: Limits) -> Graph:
    """``source`` as a graph: a Graph as it is (a library caller's, not limited), a file or Turtle
    text read within ``limits`` (bytes while reading, triples while parsing, then actions and list
    lengths).

    Raises:
        LimitExceeded: over a limit (``limit`` names it).
        InputError: unreadable or malformed input.
    """
    if isinstance(source, Graph):
        return source
    _check_bytes(input_size(source), what, limits)
    if isinstance(source, Path):
        label = str(source)
        try:
            graph = read_rdf(
                source,
                max_bytes=limits.max_plan_bytes,
                max_triples=limits.max_plan_triples,
                max_list_items=limits.max_list_items,
            )
        except LimitExceeded:
            raise
        except InputError as exc:
            if _too_large(exc):  # the file grew past the limit after stat
                raise LimitExceeded(exc.message, "max_plan_bytes") from None
            raise
    else:
        label = f"{what} text"
        graph = read_rdf(
            source,
            name=label,
            max_bytes=None,
            max_triples=limits.max_plan_triples,
            max_list_items=limits.max_list_items,
        )
    check_plan_work(graph, label, limits)
    return graph


def read_start_input(
    plan: Graph | str | Path, fleet: Graph | str | Path | None, limits: Limits
) -> tuple[Graph, Graph | None]:
    """A start's plan and fleet as graphs (:func:`read_plan_input`); their bytes *together* are
    within ``max_plan_bytes``."""
    _check_bytes(input_size(plan) + input_size(fleet), "plan", limits)
    return read_plan_input(plan, "plan", limits), None if fleet is None else read_plan_input(
        fleet, "fleet", limits
    )


def _check_bytes(size: int, what: str, limits: Limits) -> None:
    if size > limits.max_plan_bytes:
        raise LimitExceeded(
            f"the {what} is {size} bytes, over the limit of {limits.max_plan_bytes}", "max_plan_bytes"
        )


def _too_large(exc: InputError) -> bool:
    return "limit for RDF input" in exc.message


@dataclass(frozen=True)
class Precheck:
    """A plan's validation report, with the fleet and the preconditions it was checked against."""

    known: frozenset[Triple]
    state: PreconditionState
    report: ValidationReport

    def holds(self, known: Graph, state: PreconditionState) -> bool:
        """True when ``known`` and ``state`` are those of the check: the report is still the answer."""
        return self.state == state and len(known) == len(self.known) and all(t in self.known for t in known)


def precheck(plan: Graph, known: Graph, state: PreconditionState) -> Precheck:
    """Validate ``plan`` against ``known`` (the fleet) and ``state``: the slow part of a start."""
    return Precheck(frozenset(known), state, validate_plan(plan, known, state=state))
