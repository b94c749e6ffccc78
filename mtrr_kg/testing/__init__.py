"""Testing your rules, plans and tools against mtrr-kg without vehicles, broker or servers.

The way httpx ships ``MockTransport``, mtrr-kg ships the rig its own tests use (docs/testing.md):

* :class:`FakeClock` — the manager's clock, moving only when read (one second by default) or
  :meth:`~FakeClock.advance`\\ d by the test.
* :class:`InProcessBus` — the in-process transport (:mod:`mtrr_kg.transport.inprocess`): MQTT topic
  semantics, delivery only when pumped, so a test steps the whole system deterministically.
* :class:`ScriptedFleet` — vehicles on that bus that record what the manager sends them and report
  (task status, state vectors) when the test says so.
* :func:`manager_rig` / :class:`ManagerRig` — a whole manager (in-memory graph, SQLite history, the
  bus, the scripted fleet, a fake clock, every notification kept) in one ``with`` block.
* :func:`state_vector` / :func:`task_status` — report payloads as vehicles publish them.
* :func:`wait_until` / :func:`wait_for` — polling with a timeout, for tests with real processes.

Real processes, all on 127.0.0.1 only and in temporary folders: :mod:`mtrr_kg.testing.mosquitto`
(a private Mosquitto broker), :mod:`mtrr_kg.testing.servers` (``oxigraph serve``, Virtuoso),
:mod:`mtrr_kg.testing.browser` (``mtrr serve`` with its console, headless Chromium) and
:mod:`mtrr_kg.testing.network` (free ports). They are not imported by this module.
"""

from __future__ import annotations

from mtrr_kg.testing.clock import FakeClock
from mtrr_kg.testing.fleet import ScriptedFleet, ScriptedVehicle
from mtrr_kg.testing.payloads import state_vector, task_status
from mtrr_kg.testing.rig import ManagerRig, manager_rig
from mtrr_kg.testing.waiting import wait_for, wait_until
from mtrr_kg.transport.inprocess import InProcessBus

__all__ = [
    "FakeClock",
    "InProcessBus",
    "ManagerRig",
    "ScriptedFleet",
    "ScriptedVehicle",
    "manager_rig",
    "state_vector",
    "task_status",
    "wait_for",
    "wait_until",
]
