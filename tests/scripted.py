"""Scripted vehicles for manager tests: they record what the manager sends and report on command."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from typing import Any

from mtrr_kg import protocol
from mtrr_kg.transport import InProcessBus


class FakeClock:
    """A clock that advances one second per reading: deterministic and strictly increasing."""

    def __init__(self, start: datetime | None = None) -> None:
        self.now = start or datetime(2026, 12, 12, 10, 0, tzinfo=UTC)

    def __call__(self) -> datetime:
        self.now += timedelta(seconds=1)
        return self.now


@dataclass
class ScriptedVehicle:
    codename: str
    tasks: list[dict[str, Any]] = field(default_factory=list)  # every task message received, in order
    plans: list[dict[str, Any]] = field(default_factory=list)  # full-plan messages
    controls: list[dict[str, Any]] = field(default_factory=list)

    @property
    def last_task(self) -> str:
        return str(self.tasks[-1]["task"])


class ScriptedFleet:
    """Listens on every vehicle's tasks and control topics of an in-process bus."""

    def __init__(self, bus: InProcessBus) -> None:
        self.bus = bus
        self.vehicles: dict[str, ScriptedVehicle] = {}
        self._ids = itertools.count(1)
        self._clock = FakeClock()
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
        """Publish a task status for ``task`` (default: the last task received) and deliver it."""
        v = self[codename]
        last = v.tasks[-1] if v.tasks else {"task": "", "mission": ""}
        msg_id = msg_id or f"{codename}-{next(self._ids)}"
        payload = {
            "vehicle": codename,
            "mission": mission or last["mission"],
            "task": task or last["task"],
            "status": status,
            "time": protocol.format_time(self._clock()),
            "msg_id": msg_id,
        }
        self.bus.publish(protocol.status_topic(codename), payload)
        self.bus.pump()
        return msg_id

    def state(self, codename: str, **values: Any) -> None:
        payload = {
            "vehicle": codename,
            "time": protocol.format_time(self._clock()),
            "lat": 63.44,
            "lon": 10.35,
            "depth": 5.0,
            "altitude": 20.0,
            "speed": 1.5,
            "heading": 90.0,
            "msg_id": f"{codename}-sv-{next(self._ids)}",
        }
        payload.update(values)
        self.bus.publish(protocol.state_topic(codename), payload, qos=0)
        self.bus.pump()
