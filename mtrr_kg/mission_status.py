"""What ``mtrr mission status`` shows of a mission: its summary plus the work that waits for someone.

Besides each vehicle's progress (:meth:`~mtrr_kg.manager.MissionRuntime.summary`), an operator needs
what is *open*: remaining work proposed for reassignment (it waits for ``mtrr mission reassign``),
tasks held back by ``mtrr:dependsOn`` (they wait for another action) and inferred events raised and
not cleared (they describe a situation that still holds).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING, Any

from mtrr_kg.inference import InferredEvent
from mtrr_kg.protocol import format_time

if TYPE_CHECKING:
    from mtrr_kg.manager import MissionRuntime

__all__ = ["mission_status"]


def mission_status(rt: MissionRuntime, events: Iterable[InferredEvent]) -> dict[str, Any]:
    """``rt``'s summary with its open ``proposals``, ``waiting`` tasks and open ``events`` (lists,
    empty when there are none); ``events`` are the mission's open inferred events."""

    def codename(iri: str) -> str:
        vv = rt.vehicles.get(iri)
        return vv.codename if vv is not None else iri

    out = rt.summary()
    out["proposals"] = [
        {
            "vehicle": codename(p.source),
            "reason": p.reason,
            "actions": [high for high, _steps in p.units],
            "lost": p.lost,
            "accept": f"mtrr mission reassign {rt.mission_id} {codename(p.source)} --to VEHICLE",
            "decline": f"mtrr mission reassign {rt.mission_id} {codename(p.source)} --decline",
        }
        for _source, p in sorted(rt.proposals.items(), key=lambda item: codename(item[0]))
    ]
    out["waiting"] = [
        {"task": task, "vehicle": codename(vehicle), "depends_on": list(deps)}
        for task, (vehicle, deps) in sorted(rt.waiting.items())
    ]
    out["events"] = [
        {
            "class": e.cls,
            "vehicle": e.vehicle,
            "severity": e.severity,
            "since": format_time(e.time),
            "description": e.description,
            "event": e.iri,
        }
        for e in events
    ]
    return out
