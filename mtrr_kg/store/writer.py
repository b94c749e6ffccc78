"""The batched graph writer: feeds the graph from the history's journal, past a watermark.

The history is the journal of record (DESIGN.md, bottom-up flow): a report is acknowledged once its
history transaction commits, and that transaction also appended a ``graph_journal`` entry. The writer
copies entries past its watermark into the graph in batches: one N-Quads load for every new node of
the batch (state vectors, status and event reports, dispatches), one ``DELETE/INSERT`` for the mission
and task states set in the batch, and one update moving every vehicle's
current-state pointer (``?vehicle mtrr:currentState ?vector`` in the fleet graph) to its latest vector
by time: whatever the pointer names is removed by pattern, and the writer remembers only the times of
the vectors it pointed to, to tell a late report (see :meth:`GraphWriter._move_pointers`).

Replays are harmless: every node IRI is minted deterministically from msg ids (or, for dispatches, the
journal sequence number), loading a quad twice adds nothing, and the state and pointer updates set
values. So the watermark is persisted only *after* the graph accepted the batch - and, for a store
whose writes are not durable on return (embedded RocksDB), only after ``graph.flush()``, at most every
``checkpoint_every`` seconds and at :meth:`flush`/:meth:`stop`. A crash anywhere replays from the last
persisted watermark and the graph ends with exactly the journaled facts.

Two ways to drive it: step by step (:meth:`pump`, :meth:`flush`; no threads, for tests and the core),
or :meth:`start` a background thread that writes as soon as ``batch_size`` entries are pending or
``max_delay`` seconds have passed, and retries with capped exponential backoff while the graph raises
:class:`StoreError` (intake into the history goes on meanwhile; the writer catches up later).
"""

from __future__ import annotations

import logging
import threading
import time as _time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import datetime
from typing import Any

import pyoxigraph as ox
from rdflib import URIRef

from mtrr_kg import vocab
from mtrr_kg.errors import MtrrError, StoreError
from mtrr_kg.model import Task
from mtrr_kg.store import rdfmap
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.history import History, JournalEntry, journal

__all__ = ["GraphWriter", "WriterStats"]

log = logging.getLogger(__name__)

VehicleIris = Mapping[str, str] | Callable[[str], str | None]

# Sets one value per (graph, subject, predicate): replaces whatever value was there.
_SET_VALUES = """DELETE { GRAPH ?g { ?s ?p ?old } }
INSERT { GRAPH ?g { ?s ?p ?o } }
WHERE {
  %s
  OPTIONAL { GRAPH ?g { ?s ?p ?old } }
}"""
_FLEET = rdfmap.iri(str(vocab.FLEET_GRAPH))
_CURRENT_STATE = rdfmap.iri(str(vocab.currentState))
_TIME = rdfmap.iri(str(vocab.time))
# The pointers of vehicles the writer does not know yet (its first batch with each, after a start):
# every object the fleet graph names (of any term type, from any writer) and the time of the vector
# each names, compared in Python.
_READ_POINTERS = f"""SELECT ?v ?old ?ot WHERE {{
  %s
  GRAPH {_FLEET} {{ ?v {_CURRENT_STATE} ?old }}
  OPTIONAL {{ GRAPH ?og {{ ?old {_TIME} ?ot }} }}
}}"""
# Moves pointers in one atomic update: removes whatever each vehicle's pointer names in the fleet
# graph (looked up by subject: no time lookup), then names the new vector. Every term is serialized
# by pyoxigraph's term classes (rdfmap.iri and the vectors' nodes): checked, nothing from the wire
# goes in as text.
_MOVE_POINTERS = f"""DELETE {{ GRAPH {_FLEET} {{ ?v {_CURRENT_STATE} ?old }} }}
WHERE {{
  %s
  GRAPH {_FLEET} {{ ?v {_CURRENT_STATE} ?old }}
}} ;
INSERT DATA {{ GRAPH {_FLEET} {{
%s
}} }}"""
#: Vehicles whose pointer the writer remembers; beyond, it forgets them all and reads them again.
MAX_POINTERS = 100_000

# Mission and task states are individuals of the ontology (mtrr:MissionActive, mtrr:TaskRunning, …).
_MISSION_STATE = rdfmap.iri(vocab.missionState)
_TASK_STATE = rdfmap.iri(vocab.taskState)
_MISSION_STATES = {name: rdfmap.iri(node) for name, node in vocab.MISSION_STATES.items()}
_TASK_STATES = {name: rdfmap.iri(node) for name, node in vocab.TASK_STATES.items()}


@dataclass
class WriterStats:
    """What the writer has done since it was made."""

    batches: int = 0
    entries: int = 0
    last_flush_ms: float = 0.0  # time of the last batch's graph writes
    errors: int = 0  # failed graph writes (each retried)
    skipped: int = 0  # journal entries that could not be turned into RDF (logged; stay in history)
    last_error: str | None = None


def _plan_change(
    graph: str, p: list[Any], chunks: list[str], values: dict[tuple[str, str, str], str]
) -> None:
    """A plan change (journal kind ``plan``) into the batch: each value it took out is set to the one
    it put in for the same node and property (a change only takes out values of functional
    properties), or to none; the rest it put in is loaded. Later entries of the batch win, as for
    states; replaying it sets the same values again."""
    removed, added = _ntriples(p[1]), _ntriples(p[2])
    for s, pred, _o in removed:
        values[(graph, s, pred)] = "UNDEF"
    for s, pred, o in added:
        if (graph, s, pred) in values:
            values[(graph, s, pred)] = o
        else:
            chunks.append(f"{s} {pred} {o} {graph} .\n")


def _ntriples(text: str) -> list[tuple[str, str, str]]:
    """The triples of N-Triples ``text`` as serialized terms (pyoxigraph writes them)."""
    if not text.strip():
        return []
    return [
        (str(q.subject), str(q.predicate), str(q.object))
        for q in ox.parse(text.encode(), ox.RdfFormat.N_TRIPLES)
    ]


class GraphWriter:
    """Writes the history's journal into ``graph`` in batches; see the module docstring.

    Args:
        history: the history holding the journal and the watermark.
        graph: the graph store to feed.
        batch_size: entries per :meth:`pump`; the background thread writes as soon as this many are
            pending.
        max_batch: most entries per graph write when catching up (:meth:`flush`, and the thread with a
            deep backlog): the engine's bulk loader costs much less per quad in large calls
            (default ``10 * batch_size``).
        max_delay: longest a journaled entry waits before the background thread writes it (s).
        vehicle_iris: for entries journaled without a vehicle IRI (older ones, library callers):
            codename → vehicle IRI (a mapping or a callable returning None when unknown); otherwise
            the IRIs recorded with the vector's mission, else ``data_iri("vehicle", codename)``.
        name: the watermark's name in the history (one per graph fed from the same history).
        replay: write everything past the persisted watermark now (a StoreError is logged and left to
            :meth:`start`/:meth:`flush` to retry).
        bulk: load batches with the store's bulk loader (:meth:`GraphStore.bulk_load`: not atomic,
            which replays make harmless; embedded pyoxigraph's is the fast one) when a write holds at
            least ``bulk_min`` entries (a replay, a deep backlog): each embedded bulk call costs ~100 ms
            on disk whatever its size. False always uses the atomic ``GraphStore.load``.
        checkpoint_every: for a graph whose writes are not durable on return, how often (s) to flush
            it and persist the watermark; longer means fewer flushes and a longer (harmless) replay.
    """

    def __init__(
        self,
        history: History,
        graph: GraphStore,
        *,
        batch_size: int = 500,
        max_batch: int | None = None,
        max_delay: float = 0.2,
        vehicle_iris: VehicleIris | None = None,
        name: str = "graph",
        replay: bool = True,
        retry_base: float = 0.1,
        retry_max: float = 5.0,
        checkpoint_every: float = 5.0,
        bulk: bool = True,
        bulk_min: int = 2000,
    ) -> None:
        if batch_size < 1:
            raise ValueError("batch_size must be at least 1")
        self.history = history
        self.graph = graph
        self.batch_size = batch_size
        self.max_batch = max(batch_size, max_batch if max_batch is not None else 10 * batch_size)
        self.max_delay = max_delay
        self.name = name
        self.retry_base = retry_base
        self.retry_max = retry_max
        self.checkpoint_every = checkpoint_every
        self.bulk = bulk
        #: Fewest entries in one write for the bulk loader to be used (see ``bulk``).
        self.bulk_min = bulk_min
        self.stats = WriterStats()
        self._vehicle_iris = vehicle_iris
        self._missions: dict[str, tuple[str, dict[str, str]]] = {}  # id → (IRI, codename → IRI)
        self._minted: dict[str, str] = {}  # codename → minted vehicle IRI
        #: vehicle IRI → utc_key of the time of the vector the graph's pointer names, as this writer
        #: last set or read it: only to tell a late report (see :meth:`_move_pointers`).
        self._pointers: dict[str, str] = {}
        self._lock = threading.RLock()
        self._cv = threading.Condition()
        self._pending = 0
        self._failures = 0
        self._last_unexpected: str | None = None  # logged with its traceback once, not per retry
        self._stopping = threading.Event()
        self._thread: threading.Thread | None = None
        self._persisted = history.watermark(name)
        self._persisted_at = _time.monotonic()
        #: The last journal sequence number the graph holds (persisted lazily; see the module docstring).
        self.watermark = self._persisted
        history.add_journal_listener(self.notify)
        if replay:
            try:
                self.flush()
            except StoreError as exc:
                log.warning("graph writer %s: replay deferred, the graph refused it: %s", name, exc)

    # --- state ---
    @property
    def backlog(self) -> int:
        """Journal entries not yet in the graph."""
        return self.history.journal_backlog(self.watermark)

    @property
    def pending(self) -> int:
        """Entries journaled and not yet written, as counted from the history's notifications: no
        query, so cheap enough to read on every request (the SPARQL endpoint's admission control);
        it may count more than were journaled until the writer next finds the journal drained."""
        return self._pending

    @property
    def retry_delay(self) -> float:
        """How long the background thread waits before retrying after the current run of failures."""
        if self._failures == 0:
            return 0.0
        return float(min(self.retry_max, self.retry_base * 2 ** (self._failures - 1)))

    def notify(self, count: int | None = None) -> None:
        """New journal entries were committed (``count`` of them, when known); wakes the thread early
        when a full batch is pending. The history calls this itself after each journaling commit."""
        with self._cv:
            self._pending += count or 1
            if self._pending >= self.batch_size:
                self._cv.notify()

    # --- stepping ---
    def pump(self, limit: int | None = None) -> int:
        """Write one batch (``limit`` entries, default ``batch_size``) past the watermark, if any;
        returns the number of entries written.

        Raises StoreError (counted in ``stats``) when the graph or the history refuses, or when
        writing the batch failed in any other way (an unexpected error is logged with its traceback
        once and raised as a StoreError, so that the thread, :meth:`flush` and :meth:`stop` retry or
        give up as for an outage); the watermark stays put.
        """
        with self._lock:
            try:
                return self._pump(limit or self.batch_size)
            except MtrrError as exc:
                self._failed(str(exc))
                raise
            except Exception as exc:
                self._failed(repr(exc))
                if self.stats.last_error != self._last_unexpected:
                    self._last_unexpected = self.stats.last_error
                    log.exception("graph writer %s: unexpected failure writing a batch", self.name)
                raise StoreError(f"graph writer {self.name}: writing a batch failed: {exc!r}") from exc

    def _failed(self, error: str) -> None:
        self._failures += 1
        self.stats.errors += 1
        self.stats.last_error = error

    def _pump(self, limit: int) -> int:
        entries = self.history.journal_after(self.watermark, limit)
        if not entries:
            # The journal is drained: whatever was counted as pending (``notify`` calls can count
            # more than was journaled) is not. Left high, it kept the thread from ever waiting, and
            # it re-read the empty journal in a loop that held the GIL from every other thread.
            with self._cv:
                self._pending = 0
            return 0
        started = _time.perf_counter()
        self._apply(entries)
        self._failures = 0
        self.watermark = entries[-1].seq
        self.stats.batches += 1
        self.stats.entries += len(entries)
        self.stats.last_flush_ms = (_time.perf_counter() - started) * 1000.0
        with self._cv:
            self._pending = max(0, self._pending - len(entries))
        self._checkpoint(force=self.graph.durable_writes)
        return len(entries)

    def flush(self) -> int:
        """Write everything pending (mission end, shutdown) and persist the watermark durably.

        Returns the number of entries written; raises StoreError when the graph refuses.
        """
        with self._lock:
            total = 0
            while n := self.pump(self.max_batch):
                total += n
            self._checkpoint(force=True)
            return total

    def _checkpoint(self, *, force: bool) -> None:
        if self.watermark == self._persisted:
            return
        if not force and _time.monotonic() - self._persisted_at < self.checkpoint_every:
            return
        if not self.graph.durable_writes:
            self.graph.flush()  # the graph's copy must be on disk before the watermark says so
        try:
            self.history.set_watermark(self.name, self.watermark)
        except MtrrError as exc:  # the graph has the batch: a later checkpoint (or a replay) covers it
            log.warning("graph writer %s: watermark %d not persisted yet: %s", self.name, self.watermark, exc)
            return
        self._persisted = self.watermark
        self._persisted_at = _time.monotonic()

    # --- building the batch ---
    def _mission(self, mission_id: str) -> tuple[str, dict[str, str]]:
        found = self._missions.get(mission_id)
        if found is None:
            rec = self.history.mission(mission_id)
            if rec is None:  # journaled without a recorded mission: mint its node
                found = (str(vocab.data_iri("mission", mission_id)), {})
            else:
                found = (rec.iri, {code: iri for iri, code in rec.vehicles.items()})
            self._missions[mission_id] = found
        return found

    def _vehicle(self, codename: str, mission_id: str | None, recorded: str | None = None) -> str:
        # The IRI journaled with the report wins: the graph is then the same whether this entry is
        # written live or replayed after a crash, before or after the registry is loaded.
        if recorded is not None:
            return recorded
        resolver = self._vehicle_iris
        found: str | None = None
        if callable(resolver):
            found = resolver(codename)
        elif resolver is not None:
            found = resolver.get(codename)
        if found is None and mission_id is not None:
            found = self._mission(mission_id)[1].get(codename)
        if found is None:
            found = self._minted.get(codename)
            if found is None:
                found = self._minted[codename] = str(vocab.data_iri("vehicle", codename))
        return found

    def _apply(self, entries: list[JournalEntry]) -> None:
        chunks: list[str] = []
        values: dict[tuple[str, str, str], str] = {}  # (graph, subject, predicate) → object, all serialized
        # vehicle IRI → (rdfmap.utc_key of the time, vector, time literal)
        pointer: dict[str, tuple[str, str, str]] = {}
        for e in entries:
            try:
                self._entry(e, chunks, values, pointer)
            except (ValueError, TypeError, KeyError, IndexError) as exc:
                self.stats.skipped += 1
                log.error("graph writer %s: journal entry %d (%s) skipped: %s", self.name, e.seq, e.kind, exc)
        try:
            if chunks:
                # The bulk loader writes SST files per call: ~100 ms whatever the size, so it only
                # pays off when catching up on a deep backlog; live batches go through the atomic load.
                self._load("".join(chunks), bulk=len(entries) >= self.bulk_min)
            if values:
                rows = [(g, s, p, o) for (g, s, p), o in values.items()]
                self.graph.update(_SET_VALUES % rdfmap.values_block(("g", "s", "p", "o"), rows))
            if pointer:
                self._move_pointers(pointer)
        except BaseException:
            # A write reported failed may have been applied (a lost reply): the times remembered
            # for these vehicles are no longer known to be the graph's, so read them again.
            for v in pointer:
                self._pointers.pop(v, None)
            raise

    def _move_pointers(self, pointer: dict[str, tuple[str, str, str]]) -> None:
        """Move each vehicle's ``mtrr:currentState`` to the batch's latest vector of it, unless the
        vector it names now is later (a late report), in one atomic update: a ``DELETE … WHERE``
        that removes whatever the fleet graph's pointers of these vehicles name (any term, however
        many, written by any writer), then an ``INSERT DATA`` of the new ones.

        To tell a late report, the writer remembers the *time* of the vector each vehicle's pointer
        names (``_pointers``) and reads the graph only for vehicles it has not met yet. It does not
        trust what it remembers for anything else: the removal is by pattern, so a pointer another
        writer set, or one a lost reply left applied, is replaced all the same. What it remembers is
        updated only once the graph took the update, and :meth:`_apply` forgets the batch's
        vehicles on any failure (a failed update may have been applied), so they are read again. A
        pointer removed behind its back (a vehicle taken out of the registry) is simply set again
        by the vehicle's next vector."""
        known = self._pointers
        unknown = [v for v in pointer if v not in known]
        if unknown and len(known) + len(unknown) > MAX_POINTERS:
            known.clear()  # vehicle IRIs come from the wire: what is remembered stays bounded
            unknown = list(pointer)
        found = self._read_pointers(unknown) if unknown else {}
        moved: dict[str, str] = {}
        rows: list[tuple[str, str]] = []
        for v, (key, node, _) in pointer.items():
            latest: str | None = None
            several = False
            old_key: str | None
            if v in found:
                old_key, latest, several = found[v]
            else:
                old_key = known.get(v)
            if old_key is not None and old_key > key:  # the graph names a later vector: a late report
                if several and latest is not None:  # one pointer per vehicle: keep the latest only
                    rows.append((rdfmap.iri(v), latest))
                moved[v] = old_key
                continue
            rows.append((rdfmap.iri(v), node))
            moved[v] = key
        if rows:
            vehicles = rdfmap.values_block(("v",), [[v] for v, _ in rows])
            added = "\n".join(f"{v} {_CURRENT_STATE} {sv} ." for v, sv in rows)
            self.graph.update(_MOVE_POINTERS % (vehicles, added))
        known.update(moved)

    def _read_pointers(self, vehicles: list[str]) -> dict[str, tuple[str, str | None, bool]]:
        """What the fleet graph's pointers of ``vehicles`` (IRIs) name: vehicle IRI → (utc_key of
        the latest time among the vectors they name, that vector serialized when it is an IRI,
        whether the vehicle has several pointers). A vehicle with no pointer is absent; one whose
        vector has no readable time, or that names no IRI (a blank node, a literal: not a vector
        this writer made), gets the key ``""``, which any vector moves. So a key above ``""`` always
        comes with its IRI."""
        values = rdfmap.values_block(("v",), [[rdfmap.iri(v)] for v in vehicles])
        found: dict[str, tuple[str, str | None, bool]] = {}
        seen: dict[str, set[object]] = {}
        for row in self.graph.select(_READ_POINTERS % values):
            v, old, ot = str(row["v"]), row.get("old"), row.get("ot")
            key = ""
            if ot is not None and isinstance(old, URIRef):  # the writer names vectors by IRI only
                try:
                    key = rdfmap.utc_key(datetime.fromisoformat(str(ot)))
                except (ValueError, TypeError, OverflowError):  # not a dateTime we wrote: the oldest
                    key = ""
            nodes = seen.setdefault(v, set())
            nodes.add(old)
            node = rdfmap.iri(str(old)) if isinstance(old, URIRef) else None
            previous = found.get(v)
            if previous is None or key > previous[0]:
                found[v] = (key, node, len(nodes) > 1)
            else:
                found[v] = (previous[0], previous[1], len(nodes) > 1)
        return found

    def _entry(
        self,
        e: JournalEntry,
        chunks: list[str],
        values: dict[tuple[str, str, str], str],
        pointer: dict[str, tuple[str, str, str]],
    ) -> None:
        p, mid = e.payload, e.mission_id
        graph = rdfmap.mission_graph_of(mid)
        mission_iri = self._mission(mid)[0] if mid is not None else None
        if e.kind == journal.SV:
            self._state_vector(p, mid, mission_iri, graph, chunks, pointer)
        elif e.kind == journal.STATUS and mid is not None and mission_iri is not None:
            r = journal.status_record(mid, p)
            vehicle = self._vehicle(r.vehicle, mid, journal.vehicle_iri_of(e.kind, p))
            chunks.append(rdfmap.status_nquads(r, vehicle, mission_iri, graph))
        elif e.kind == journal.EVENT:
            ev = journal.event_record(p)
            vehicle = self._vehicle(ev.vehicle, mid, journal.vehicle_iri_of(e.kind, p))
            chunks.append(rdfmap.event_nquads(ev, vehicle, mission_iri, graph))
        elif e.kind == journal.DISPATCH and mid is not None and mission_iri is not None:
            vehicle_iri, task_iri, task_type, level, seq, when = p
            task = Task(mid, task_iri, task_type, level, seq)
            node = URIRef(vocab.data_iri("dispatch", mid, str(e.seq)))
            at = datetime.fromisoformat(when)
            chunks.append(rdfmap.dispatch_nquads(node, task, vehicle_iri, mission_iri, at, graph))
        elif e.kind == journal.MISSION and mid is not None:
            values[(rdfmap.iri(graph), rdfmap.iri(p[0]), _MISSION_STATE)] = _MISSION_STATES[p[1]]
        elif e.kind == journal.TASK and mid is not None:
            values[(rdfmap.iri(graph), rdfmap.iri(p[0]), _TASK_STATE)] = _TASK_STATES[p[1]]
        elif e.kind == journal.PLAN and mid is not None:
            _plan_change(rdfmap.iri(graph), p, chunks, values)
        else:
            raise ValueError(f"unknown journal entry kind {e.kind!r} (mission {mid!r})")

    def _state_vector(
        self,
        p: list[Any],
        mid: str | None,
        mission_iri: str | None,
        graph: URIRef,
        chunks: list[str],
        pointer: dict[str, tuple[str, str, str]],
    ) -> None:
        vehicle = self._vehicle(p[0], mid, journal.vehicle_iri_of(journal.SV, p))
        fast = rdfmap.journaled_state_vector_nquads(p, vehicle, mission_iri, graph)
        if fast is not None:
            text, node, literal, key = fast
        else:  # a time not written in UTC: through the record
            v = journal.sv_record(p)
            text = rdfmap.state_vector_nquads(v, vehicle, mission_iri, graph)
            node = f"<{rdfmap.report_node('sv', v.vehicle, v.msg_id)}>"
            literal, key = rdfmap.date_time(v.time), rdfmap.utc_key(v.time)
        chunks.append(text)
        latest = pointer.get(vehicle)
        if latest is None or key >= latest[0]:
            pointer[vehicle] = (key, node, literal)

    def _load(self, data: str, *, bulk: bool) -> None:
        if bulk and self.bulk:
            # Batches are idempotent (deterministic IRIs) and replayed until the watermark moves, so
            # a store's non-atomic bulk loader (embedded pyoxigraph's is about 3x faster) is safe
            # here: a batch cut short by a crash is simply written again.
            self.graph.bulk_load(data)
        else:
            self.graph.load(data, "nquads")

    # --- the background thread ---
    def start(self) -> None:
        """Run the writer in a background thread (replaying first what the graph lacks)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._stopping.clear()
        self.history.add_journal_listener(self.notify)  # again, after a stop()
        self._thread = threading.Thread(target=self._run, name=f"graph-writer-{self.name}", daemon=True)
        self._thread.start()
        with self._cv:
            self._cv.notify()

    def stop(self, timeout: float | None = 30.0) -> None:
        """Stop the thread and flush. A graph that refuses the final flush is logged, not raised:
        the entries stay in the journal and are replayed by the next writer."""
        self._stopping.set()
        with self._cv:
            self._cv.notify()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        try:
            self.flush()
        except StoreError as exc:
            log.warning(
                "graph writer %s: %d entries left for replay: %s", self.name, self._backlog_or(-1), exc
            )
        self.history.remove_journal_listener(self.notify)

    def _backlog_or(self, default: int) -> int:
        try:
            return self.backlog
        except MtrrError:
            return default

    def _run(self) -> None:
        while not self._stopping.is_set():
            with self._cv:
                if self._pending < self.batch_size:
                    self._cv.wait(self.max_delay)
            if self._stopping.is_set():
                return
            try:
                while self.pump(self.max_batch) >= self.batch_size and not self._stopping.is_set():
                    pass
            except MtrrError as exc:  # counted by pump()
                delay = self.retry_delay
                log.warning("graph writer %s: write failed, retrying in %.2fs: %s", self.name, delay, exc)
                self._stopping.wait(delay)
            except Exception as exc:  # never let the thread die silently: the journal would stall
                self.stats.errors += 1
                self.stats.last_error = repr(exc)
                self._failures += 1
                log.exception("graph writer %s: unexpected failure", self.name)
                self._stopping.wait(self.retry_delay)
