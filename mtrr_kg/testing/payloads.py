"""Vehicle reports as the protocol carries them (JSON objects), for tests to publish or to send raw.

The values are those of the example fleet in Trondheim harbour; any field can be overridden. A
payload is a plain ``dict``: :func:`mtrr_kg.transport.base.encode` (or ``json.dumps``) makes bytes.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from mtrr_kg import protocol

__all__ = ["state_vector", "task_status"]


def _time(when: datetime | str) -> str:
    return when if isinstance(when, str) else protocol.format_time(when)


def state_vector(codename: str, *, time: datetime | str, msg_id: str, **values: Any) -> dict[str, Any]:
    """A state vector of ``codename`` (position in the example area, 5 m deep, 1.5 m/s), with
    ``values`` replacing or adding fields (``battery=15.0``, ``salinity=34.2``, ``lat=…``)."""
    return {
        "vehicle": codename,
        "time": _time(time),
        "lat": 63.44,
        "lon": 10.35,
        "depth": 5.0,
        "altitude": 20.0,
        "speed": 1.5,
        "heading": 90.0,
        "msg_id": msg_id,
        **values,
    }


def task_status(
    codename: str, *, mission: str, task: str, status: str, time: datetime | str, msg_id: str, **values: Any
) -> dict[str, Any]:
    """A task status report (``status``: RUNNING, COMPLETED, FAILED, …; ``progress=…`` and the
    like in ``values``)."""
    return {
        "vehicle": codename,
        "mission": mission,
        "task": task,
        "status": status,
        "time": _time(time),
        "msg_id": msg_id,
        **values,
    }
