"""A whole manager in one process, for tests: in-memory graph, SQLite history, in-process bus,
scripted fleet, fake clock, and every notification kept.

Nothing in it opens a socket or starts a thread: the bus delivers only when pumped (the scripted
fleet pumps after each report), so a test steps the mission and checks the outcome after each step.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import datetime
from pathlib import Path
from typing import Any, Self

from mtrr_kg.manager import MissionManager
from mtrr_kg.model import Notification
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing.clock import FakeClock
from mtrr_kg.testing.fleet import ScriptedFleet
from mtrr_kg.transport.inprocess import InProcessBus

__all__ = ["ManagerRig", "manager_rig"]


@dataclass
class ManagerRig:
    """The parts of a running manager a test looks at.

    Attributes:
        graph: the graph store (``memory:``).
        history: the relational history (SQLite).
        bus: the in-process bus; the manager and :attr:`fleet` are subscribed to it.
        manager: the mission manager, attached to :attr:`bus`, reading :attr:`clock`.
        fleet: the scripted vehicles.
        clock: the manager's clock.
        notes: every notification the manager sent, in order.
    """

    graph: GraphStore
    history: History
    bus: InProcessBus
    manager: MissionManager
    fleet: ScriptedFleet
    clock: Callable[[], datetime]
    notes: list[Notification]

    def kinds(self) -> list[str]:
        """The kinds of the notifications so far, in order."""
        return [n.kind for n in self.notes]

    def of(self, kind: str) -> list[Notification]:
        """The notifications of ``kind`` so far, in order."""
        return [n for n in self.notes if n.kind == kind]

    def finish(self, codename: str, *, mission: str | None = None, limit: int = 20) -> None:
        """``codename`` reports COMPLETED for whatever it is sent until its plan in ``mission`` (the
        first mission by default) is over; AssertionError after ``limit`` reports."""
        rt = self.manager.missions[mission] if mission else next(iter(self.manager.missions.values()))
        vv = rt.by_codename(codename)
        assert vv is not None, f"{codename} is not in mission {rt.mission_id!r}"
        for _ in range(limit):
            if vv.finished or not vv.dispatched:
                return
            self.fleet.report(codename, "COMPLETED")
        raise AssertionError(f"{codename} did not finish in {limit} reports")

    def restart(self, *, clock: Callable[[], datetime] | None = None, **options: Any) -> MissionManager:
        """A new manager on the same stores and bus (a restart: call its ``restore()`` to take the
        missions it finds back); the old one is detached. It reads ``clock`` when given (which
        becomes :attr:`clock`), else the same clock; ``options`` go to :class:`MissionManager`."""
        self.manager.detach()
        if clock is not None:
            self.clock = clock
        manager = MissionManager(self.graph, self.history, self.bus, clock=self.clock, **options)
        manager.observe(self.notes.append)
        manager.attach()
        self.manager = manager
        return manager

    @classmethod
    @contextmanager
    def open(
        cls,
        folder: Path | None = None,
        *,
        clock: Callable[[], datetime] | None = None,
        fleet: Path | str | None = None,
        **options: Any,
    ) -> Iterator[Self]:
        """A rig (of this class: a test may add its own helpers) for the ``with`` block; see
        :func:`manager_rig`."""
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
        graph = open_graph_store("memory:")
        history = History(f"sqlite:///{folder / 'history.sqlite'}" if folder is not None else "sqlite://")
        bus = InProcessBus()
        scripted = ScriptedFleet(bus)
        the_clock = clock or FakeClock()
        manager = MissionManager(graph, history, bus, clock=the_clock, **options)
        notes: list[Notification] = []
        manager.observe(notes.append)
        if fleet is not None:
            manager.load_fleet(read_rdf(fleet))
        manager.attach()
        try:
            yield cls(graph, history, bus, manager, scripted, the_clock, notes)
        finally:
            history.close()
            graph.close()


@contextmanager
def manager_rig(
    folder: Path | None = None,
    *,
    clock: Callable[[], datetime] | None = None,
    fleet: Path | str | None = None,
    **options: Any,
) -> Iterator[ManagerRig]:
    """A :class:`ManagerRig` for the ``with`` block; the stores are closed after it.

    Args:
        folder: where the SQLite history goes (``history.sqlite``); in memory when None.
        clock: the manager's clock (default a :class:`FakeClock`, one second per reading).
        fleet: a fleet description (a Turtle file) to register before anything starts, as
            ``mtrr fleet load`` does; without it, give the fleet with each plan.
        options: more keyword arguments of :class:`MissionManager` (``inference=``,
            ``adaptation=``, ``availability=``, …).
    """
    with ManagerRig.open(folder, clock=clock, fleet=fleet, **options) as rig:
        yield rig
