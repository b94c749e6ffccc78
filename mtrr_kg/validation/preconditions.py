"""Start preconditions, from the manager's state: the mission id is unused, the vehicles are free."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

from rdflib import Graph

from mtrr_kg import vocab as V
from mtrr_kg.validation.report import Result, code_check


@dataclass(frozen=True)
class PreconditionState:
    """The manager's state a new mission is checked against.

    Attributes:
        used_mission_ids: ids of every mission the manager knows (active or finished).
        busy_vehicles: vehicle IRI → id of the active (or paused) mission holding it.
    """

    used_mission_ids: frozenset[str] = frozenset()
    busy_vehicles: Mapping[str, str] = field(default_factory=dict)


def precondition_checks(data: Graph, state: PreconditionState) -> list[Result]:
    """Findings against the manager's ``state``: a mission id already used, a vehicle busy elsewhere."""
    results: list[Result] = []
    for mission in data.subjects(V.RDF.type, V.Mission):
        for mission_id in data.objects(mission, V.missionId):
            if str(mission_id) in state.used_mission_ids:
                results.append(
                    code_check(
                        "MissionIdUnused",
                        mission,
                        f"mission id '{mission_id}' is already used",
                        value=mission_id,
                    )
                )
        for vehicle in data.objects(mission, V.assignedVehicle):
            holder = state.busy_vehicles.get(str(vehicle))
            if holder is not None:
                code = data.value(vehicle, V.codename)
                results.append(
                    code_check(
                        "VehicleAvailable",
                        vehicle,
                        f"vehicle {code or vehicle} is busy in active mission '{holder}'",
                    )
                )
    return results
