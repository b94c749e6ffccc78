"""The control station: a manager assembled with its stores, its graph writer and its transport.

``mtrr serve`` and ``mtrr demo`` both build one; a library user can too. Opening a station restores
the active missions found in the stores (a restart continues where the last run stopped).

The station builds every port the manager works through (mtrr_kg/mission/ports.py) — the graph
writer with its batch settings, the limits, the clock tolerance, the notification sinks, the end
hook — and hands them to the manager *before* it subscribes: a resumed MQTT session delivers its
backlog as soon as the subscriptions are made, and that backlog must be judged as later reports are.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from mtrr_kg import config, redaction
from mtrr_kg.audit import AuditLog, channel_hook
from mtrr_kg.clock import FutureStamps
from mtrr_kg.errors import MtrrError, StoreError
from mtrr_kg.limits import Limits
from mtrr_kg.manager import Adaptation, MissionManager, Mode
from mtrr_kg.mission.front import final_flush
from mtrr_kg.mission.ports import history_sink, transport_sink
from mtrr_kg.ontology_graph import ensure_ontology_graph
from mtrr_kg.operator import CommandChannel
from mtrr_kg.registry import AvailabilityPolicy
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.transport.base import Transport

log = logging.getLogger(__name__)


@dataclass
class Station:
    """A running manager and what it owns. ``close()`` flushes the graph and releases everything."""

    graph: GraphStore
    history: History
    writer: GraphWriter
    manager: MissionManager
    channel: CommandChannel
    transport: Transport
    restored: list[str]
    #: The audit of operator commands (mtrr_kg/audit.py), fed by the channel and the console.
    audit: AuditLog

    @classmethod
    def open(
        cls,
        transport: Transport,
        *,
        data: str | Path | None = None,
        graph_url: str | None = None,
        history_url: str | None = None,
        mode: Mode = "task",
        batch_size: int = 500,
        max_delay: float = 0.2,
        threaded_writer: bool = True,
        availability: AvailabilityPolicy | None = None,
        adaptation: Adaptation = "notify",
        intake_batch: int = 1,
        propagate_store_errors: bool = False,
        accept_unregistered: bool = False,
        limits: Limits | None = None,
        future_stamps: FutureStamps | None = None,
    ) -> Station:
        """Open the stores (creating the data folder for the default ones), reload the fleet registry,
        replay the graph past its watermark, restore active missions, and subscribe to vehicles and
        operator commands. ``adaptation`` is the reassignment policy (docs/adaptation.md). With
        ``availability``, starts check their vehicles first (docs/fleet.md);
        the caller then calls ``manager.tick()`` regularly (``mtrr serve`` does every 50 ms).

        ``intake_batch`` and ``propagate_store_errors`` are set on the manager before it subscribes: a
        resumed session delivers its backlog during the open, and it must be taken as it will be later
        (one commit per vector instead of a group commit made a restart under load take tens of s).
        ``accept_unregistered`` accepts (and announces) reports of vehicles the registry does not know;
        by default they are refused (mtrr_kg/gate.py). ``limits`` (message and plan sizes, report
        rate: mtrr_kg/limits.py; default: no rate limit) and ``future_stamps`` (the clock tolerance:
        mtrr_kg/clock.py) hold from the first message too."""
        folder = config.data_dir(data)
        g_url = config.graph_url(graph_url, folder)
        h_url = config.history_url(history_url, folder)
        if g_url.startswith("oxigraph:") or h_url.startswith("sqlite:///"):
            folder.mkdir(parents=True, exist_ok=True)
        graph = open_graph_store(g_url)
        try:
            ensure_ontology_graph(graph)  # for analysts' queries (docs/queries.md)
        except StoreError as exc:  # the manager decides from the ontology in memory: it can run without
            log.warning("ontology graph not loaded (competency queries will not answer): %s", exc)
        try:
            history = History(h_url)
        except Exception:
            graph.close()
            raise
        # The writer names vectors' vehicles by the manager's registry (codename → IRI). No replay
        # yet: restore() replays what the graph lacks past its watermark, once the registry is loaded.
        vehicle_iris: dict[str, str] = {}
        writer = GraphWriter(
            history,
            graph,
            batch_size=batch_size,
            max_delay=max_delay,
            vehicle_iris=vehicle_iris,
            replay=False,
        )
        manager = MissionManager(
            graph,
            history,
            transport,
            writer=writer,
            vehicle_iris=vehicle_iris,
            mode=mode,
            availability=availability,
            adaptation=adaptation,
            accept_unregistered=accept_unregistered,
            limits=limits,
            future_stamps=future_stamps,
            # Every notification is recorded (the journal of record), then sent to the operator.
            sinks=[history_sink(history), transport_sink(transport)],
            mission_end=final_flush,  # held vectors, timings, the graph flushed, the rules run
        )
        manager.intake_batch = max(1, intake_batch)
        manager.propagate_store_errors = propagate_store_errors
        restored = manager.restore()
        manager.attach()
        # Commands on a worker thread: a large start must not hold the transport's thread (keepalives)
        channel = CommandChannel(manager, transport, background=True)
        audit = AuditLog(
            history, graph, mission_iri=lambda m: rt.mission.iri if (rt := manager.missions.get(m)) else None
        )
        channel.audit(channel_hook(audit))
        channel.attach()
        if threaded_writer:
            writer.start()
        log.info(
            "station open: graph %s, history %s, restored %s",
            redaction.url(g_url),
            redaction.url(h_url),
            restored or "nothing",
        )
        return cls(graph, history, writer, manager, channel, transport, restored, audit)

    def step(self, ticks: int) -> None:
        """One turn of the serve loop (``mtrr serve`` calls it every 50 ms, ``ticks`` counting them):
        commit the held state vectors, let time pass (availability, pending starts), and every 20th
        turn persist timings and run the event rules over the graph as the writer left it.

        Never raises a store error: a history or graph that fails is logged and tried again on a
        later turn — one message the store refuses, or an outage, must not end the manager."""
        manager = self.manager
        steps: list[tuple[str, Callable[[], object]]] = [
            ("committing held state vectors", manager.flush_intake),
            ("tick", manager.tick),
        ]
        if ticks % 20 == 0:
            steps += [
                ("persisting timings", manager.persist_timings),
                ("event rules", lambda: manager.infer(flush=False)),
            ]
        for what, run in steps:
            try:
                run()
            except MtrrError as exc:
                log.error("%s failed (tried again later): %s", what, exc)
            except Exception:  # a bug met by one input must not end the manager either
                log.exception("%s failed unexpectedly (tried again later)", what)

    def close(self) -> None:
        """Stop intake, flush timings and the graph writer, close the stores. The broker keeps the
        subscriptions of a persistent session, so reports sent while the station is down queue there
        (QoS 1) as they do after a crash."""
        self.channel.detach(keep_session=True)
        self.manager.detach(keep_session=True)
        try:
            self.writer.stop()
            self.manager.close()
        except StoreError as exc:
            # The graph store is out (or refuses): what it misses is journaled in the history, which
            # the next start replays past the watermark, so the station still closes its stores.
            log.warning(
                "closing with the graph store behind the history (%s); it catches up at the next start", exc
            )
        finally:
            try:
                self.history.close()
            finally:
                self.graph.close()
