"""What a finished mission did: each vehicle's outcome and the mission's final state.

A mission is over when every vehicle's plan is over (or the operator aborted it). Its final state
says what happened, judged from the vehicles' outcomes:

- ``COMPLETED``: every vehicle's plan completed, or the work it left undone was completed by the
  vehicles it was reassigned to (outcome ``RECOVERED``);
- ``FAILED``: some vehicle's plan failed (a task FAILED, or contact was lost) and its work was not
  recovered;
- ``ABORTED``: the operator aborted the mission, or no vehicle completed (every plan was aborted);
- ``PARTIAL``: otherwise — some plans completed, the others were aborted or their vehicle was
  dropped at the start (unavailable): part of the work is undone, nothing failed.

The outcome goes everywhere the mission is shown: ``mission status`` (each vehicle's ``outcome``),
the history (the mission's state and, as its reason, :meth:`MissionOutcome.summary`), the
notification (``mission_completed`` / ``mission_partial`` / ``mission_aborted`` / ``mission_failed``,
detail :meth:`MissionOutcome.detail`) and the mission graph (one ``mtrr:VehicleOutcome`` per
vehicle, :meth:`MissionOutcome.quads`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, Literal

from rdflib import Literal as RdfLiteral
from rdflib import URIRef

from mtrr_kg import vocab
from mtrr_kg.fleet import PlanState, VirtualVehicle
from mtrr_kg.model import MissionState, TaskState
from mtrr_kg.store.base import Quad

__all__ = ["MissionOutcome", "Outcome", "VehicleOutcome", "final_state", "vehicle_outcome"]

#: How one vehicle's plan ended (the keys of ``vocab.PLAN_OUTCOMES``).
Outcome = Literal["COMPLETED", "RECOVERED", "FAILED", "ABORTED", "DROPPED"]
_DONE = ("COMPLETED", "RECOVERED")


@dataclass(frozen=True)
class VehicleOutcome:
    """One vehicle's part in a finished mission: its outcome and ``done`` of its ``tasks`` completed."""

    codename: str
    vehicle_iri: str
    outcome: Outcome
    done: int = 0
    tasks: int = 0

    def text(self) -> str:
        return f"{self.codename} {self.outcome} ({self.done}/{self.tasks} tasks)"


def vehicle_outcome(vv: VirtualVehicle, recovered: Callable[[], bool]) -> VehicleOutcome:
    """The outcome of ``vv``'s plan; ``recovered()`` says whether every action it left undone was
    completed by the vehicles it was reassigned to (asked only for a plan not completed)."""
    out: Outcome
    done = sum(1 for s in vv.states.values() if s is TaskState.COMPLETED)
    if vv.plan_state == PlanState.COMPLETED and done == len(vv.tasks):
        out = "COMPLETED"
    elif recovered():
        out = "RECOVERED"
    elif vv.plan_state == PlanState.COMPLETED:
        # Every task final but not all done: a plan rebuilt after a restart from SKIPPED tasks (a
        # vehicle dropped at the start, or aborted before its first dispatch).
        out = "ABORTED" if done else "DROPPED"
    else:  # a plan still running when the whole mission is aborted ends ABORTED
        out = "FAILED" if vv.plan_state == PlanState.FAILED else "ABORTED"
    return VehicleOutcome(vv.codename, vv.vehicle.iri, out, done, len(vv.tasks))


def final_state(outcomes: Iterable[Outcome]) -> MissionState:
    """The mission's final state from its vehicles' outcomes (see the module docstring)."""
    outs = list(outcomes)
    if all(o in _DONE for o in outs):
        return MissionState.COMPLETED
    if "FAILED" in outs:
        return MissionState.FAILED
    if not any(o in _DONE for o in outs):
        return MissionState.ABORTED
    return MissionState.PARTIAL


@dataclass(frozen=True)
class MissionOutcome:
    """A finished mission's final state and its vehicles' outcomes (sorted by codename)."""

    mission_id: str
    state: MissionState
    vehicles: tuple[VehicleOutcome, ...]

    @classmethod
    def judge(
        cls, mission_id: str, vehicles: Iterable[VehicleOutcome], *, aborted: bool = False
    ) -> MissionOutcome:
        """The outcome of ``vehicles``; ``aborted`` when the operator aborted the whole mission."""
        ordered = tuple(sorted(vehicles, key=lambda v: v.codename))
        state = MissionState.ABORTED if aborted else final_state(v.outcome for v in ordered)
        return cls(mission_id, state, ordered)

    @property
    def notification(self) -> str:
        """The notification kind: ``mission_completed``, ``mission_partial``, …"""
        return f"mission_{self.state.value.lower()}"

    def summary(self) -> str:
        """One line for people and for the history's reason: ``PARTIAL: MAROB ABORTED (1/3 tasks), …``."""
        return f"{self.state.value}: " + ", ".join(v.text() for v in self.vehicles)

    def detail(self) -> dict[str, Any]:
        """JSON-ready: ``{"state", "summary", "vehicles": {codename: {"outcome", "done", "tasks"}}}``."""
        return {
            "state": self.state.value,
            "summary": self.summary(),
            "vehicles": {
                v.codename: {"outcome": v.outcome, "done": v.done, "tasks": v.tasks} for v in self.vehicles
            },
        }

    def quads(self, mission_iri: str) -> list[Quad]:
        """The vehicles' outcomes in the mission graph::

        <mission> mtrr:vehicleOutcome <outcome> .
        <outcome> a mtrr:VehicleOutcome ; mtrr:outcomeOf <vehicle> ; mtrr:planOutcome mtrr:PlanAborted ;
                  mtrr:tasksCompleted 1 ; mtrr:tasksAssigned 3 .

        ``<outcome>`` is ``data_iri("outcome", mission id, codename)``: written twice, it is the same.
        """
        g = vocab.mission_graph(self.mission_id)
        mission = URIRef(mission_iri)
        out: list[Quad] = []
        for v in self.vehicles:
            node = vocab.data_iri("outcome", self.mission_id, v.codename)
            out += [
                (mission, vocab.vehicleOutcome, node, g),
                (node, vocab.RDF.type, vocab.VehicleOutcome, g),
                (node, vocab.outcomeOf, URIRef(v.vehicle_iri), g),
                (node, vocab.planOutcome, vocab.PLAN_OUTCOMES[v.outcome], g),
                (node, vocab.tasksCompleted, RdfLiteral(v.done), g),
                (node, vocab.tasksAssigned, RdfLiteral(v.tasks), g),
            ]
        return out
