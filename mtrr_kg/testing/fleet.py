"""A scripted fleet: vehicles on an in-process bus that record what the manager sends them and
report only when the test says so."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.testing.clock import FakeClock
from mtrr_kg.testing.payloads import state_vector, task_status
from mtrr_kg.transport.inprocess import InProcessBus

__all__ = ["ScriptedFleet", "ScriptedVehicle"]


@dataclass
class ScriptedVehicle:
    """What one vehicle was sent, in order of arrival (decoded JSON messages).

    Attributes:
        codename: the vehicle's codename (its topic level).
        tasks: every task message (task mode: one task per message).
        plans: every full-plan message (full mode: ``{"tasks": […]}``).
        controls: every control message (ABORT, REPORT_STATE, PAUSE, RESUME, …).
    """

    codename: str
    tasks: list[dict[str, Any]] = field(default_factory=list)
    plans: list[dict[str, Any]] = field(default_factory=list)
    controls: list[dict[str, Any]] = field(default_factory=list)

    @property
    def last_task(self) -> str:
        """The id of the last task received (IndexError when none came)."""
        return str(self.tasks[-1]["task"])


class ScriptedFleet:
    """Listens on every vehicle's tasks and control topics of ``bus``; ``fleet["NTNU"]`` is that
    vehicle's record (made on first use). :meth:`report` and :meth:`state` publish as the vehicle
    and pump the bus, so the manager has taken the report when they return.

    Report times come from the fleet's own :class:`FakeClock` (one second per report), not the
    manager's: a vehicle's clock is its own.
    """

    def __init__(self, bus: InProcessBus, *, clock: FakeClock | None = None) -> None:
        self.bus = bus
        self.vehicles: dict[str, ScriptedVehicle] = {}
        self._ids = itertools.count(1)
        self._clock = clock or FakeClock()
        bus.subscribe("mtrr/vehicles/+/tasks", self._on_task)
        bus.subscribe("mtrr/vehicles/+/control", self._on_control)

    def __getitem__(self, codename: str) -> ScriptedVehicle:
        return self.vehicles.setdefault(codename, ScriptedVehicle(codename))

    def _on_task(self, topic: str, data: bytes) -> None:
        v = self[protocol.vehicle_of(topic)[0]]
        msg = json.loads(data)
        if "tasks" in msg:
            v.plans.append(msg)
        else:
            v.tasks.append(msg)

    def _on_control(self, topic: str, data: bytes) -> None:
        self[protocol.vehicle_of(topic)[0]].controls.append(json.loads(data))

    def report(
        self,
        codename: str,
        status: str,
        *,
        task: str | None = None,
        mission: str | None = None,
        msg_id: str | None = None,
    ) -> str:
        """Publish a task status of ``codename`` for ``task`` of ``mission`` (default: the last task
        it received, and that task's mission), deliver it, and return its msg_id."""
        v = self[codename]
        last = v.tasks[-1] if v.tasks else {"task": "", "mission": ""}
        msg_id = msg_id or f"{codename}-{next(self._ids)}"
        payload = task_status(
            codename,
            mission=mission or last["mission"],
            task=task or last["task"],
            status=status,
            time=self._clock(),
            msg_id=msg_id,
        )
        self.bus.publish(protocol.status_topic(codename), payload)
        self.bus.pump()
        return msg_id

    def state(self, codename: str, **values: Any) -> None:
        """Publish a state vector of ``codename`` (QoS 0, as vehicles send them; ``values`` override
        the fields of :func:`~mtrr_kg.testing.payloads.state_vector`) and deliver it."""
        time = self._clock()
        payload = state_vector(codename, time=time, msg_id=f"{codename}-sv-{next(self._ids)}")
        payload.update(values)
        self.bus.publish(protocol.state_topic(codename), payload, qos=0)
        self.bus.pump()
