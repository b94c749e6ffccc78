"""Paper replay: the 45 missions of the SWARMs final trial (Table 3) through the manager, timed with the
manager's own instrumentation and printed beside the paper's Tables 4, 6 and 8.

Run: ``python -m benchmarks replay [--quick] [--no-server]``. Writes ``benchmarks/results/replay.md`` and
PNG plots next to it. In one run, side by side:

1. our manager, graph embedded (pyoxigraph on disk), history SQLite (WAL, synchronous=FULL);
2. our manager, graph on a real ``oxigraph serve`` (127.0.0.1, temp folder);
3. the seed's architecture rebuilt (:mod:`benchmarks.seed_arch`): per report one committed SQLite
   INSERT and one SPARQL UPDATE to the same server.

Per mission: a plan of Table 3's numbers of high- and low-level actions over its vehicles (shape in
:mod:`benchmarks.plans`), started; then Table 5's number of task status reports, of which Table 5's
``n_actions`` are COMPLETED reports that release a next task (the rest RUNNING progress reports of the
current task), interleaved evenly with Table 7's number of state vectors, the first ``n_reports_salinity``
of them carrying salinity. Vehicles are scripted on the in-process bus. Each vector is committed on its
own (``intake_batch = 1``, one report = one commit, as the paper stored them) and the graph writer is
pumped after every report, so each batch holds about one report: the trial's trickle, where the writer's
0.2 s delay rarely gathers more. At the end the mission is aborted (the trial's missions mostly stopped
before their plans ended; Table 5 has few next-action assignments) so its vehicles are free for the next.

The paper's tables are read by :mod:`benchmarks.paper`; the report and plots are
:mod:`benchmarks.replay_report`'s.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from benchmarks.paper import MissionRow, load_missions, scaled
from benchmarks.plans import build_plan
from benchmarks.replay_report import MissionTimes, ReplayRun, report
from benchmarks.seed_arch import SeedArchitecture
from mtrr_kg import protocol
from mtrr_kg.manager import MissionManager
from mtrr_kg.plan import read_rdf
from mtrr_kg.report import timing_report
from mtrr_kg.resources import examples_dir
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.transport.inprocess import InProcessBus

__all__ = ["MissionRow", "MissionTimes", "ReplayRun", "load_missions", "main", "replay", "report", "scaled"]

RESULTS = Path(__file__).resolve().parent / "results"
#: Smoke runs write here, never over the committed results.
QUICK_OUT = Path(tempfile.gettempdir()) / "mtrr-bench-quick"
#: The trial's Tables 3-8 as CSV, transcribed from the paper (benchmarks/data/paper/README.md).
PAPER = Path(__file__).resolve().parent / "data" / "paper"
T0 = datetime(2026, 3, 1, 8, 0, tzinfo=UTC)


def bulk_trickle(folder: Path, n: int) -> dict[str, float]:
    """ms per one-vector batch through the writer on an embedded on-disk graph, bulk loader vs atomic."""
    out: dict[str, float] = {}
    for bulk in (True, False):
        sub = folder / f"bulk-{bulk}"
        sub.mkdir()
        graph = open_graph_store(f"oxigraph:{sub / 'graph'}")
        history = History(f"sqlite:///{sub / 'history.sqlite'}")
        bus = InProcessBus()
        manager = MissionManager(graph, history, bus, accept_unregistered=True)  # no fleet loaded
        manager.writer.bulk = bulk
        if bulk and hasattr(manager.writer, "bulk_min"):
            manager.writer.bulk_min = 1  # force the bulk loader on every batch (the old default)
        total = 0.0
        for k in range(n):
            p = _vector("NTNU", T0 + timedelta(seconds=k), f"trickle-{k}", k)
            manager.on_state(protocol.state_topic("NTNU"), json.dumps(p).encode())
            while manager.writer.pump():
                total += manager.writer.stats.last_flush_ms
        out["bulk loader" if bulk else "atomic load"] = total / n
        manager.close()
        history.close()
        graph.close()
    return out


class _Vehicles:
    """Scripted vehicles: remember what each was sent."""

    def __init__(self, bus: InProcessBus) -> None:
        self.received: dict[str, list[dict[str, Any]]] = defaultdict(list)
        bus.subscribe("mtrr/vehicles/+/tasks", self._on_task)

    def _on_task(self, topic: str, data: bytes) -> None:
        self.received[protocol.vehicle_of(topic)[0]].append(json.loads(data))


def _schedule(row: MissionRow) -> list[str]:
    """The mission's reports in order: 'status' and 'sv', spread evenly."""
    total = row.n_status + row.n_sv
    out: list[str] = []
    s = v = 0
    for i in range(total):
        # Bresenham-like: keep the status share even along the mission.
        if v >= row.n_sv or (s < row.n_status and s * total <= i * row.n_status):
            out.append("status")
            s += 1
        else:
            out.append("sv")
            v += 1
    return out


def replay(graph_url: str, folder: Path, rows: list[MissionRow], name: str) -> ReplayRun:
    """Run every mission of ``rows`` through a fresh manager on ``graph_url``; returns its timings."""
    graph = open_graph_store(graph_url)
    history = History(f"sqlite:///{folder / 'history.sqlite'}")
    bus = InProcessBus()
    bus.keep_log = False
    trial = _Trial(bus, _Vehicles(bus), MissionManager(graph, history, bus), history)
    trial.manager.intake_batch = 1
    trial.manager.load_fleet(read_rdf(examples_dir() / "fleet.ttl"))
    trial.manager.attach()
    out: list[MissionTimes] = []
    t_wall = time.perf_counter()
    try:
        for row in rows:
            out.append(trial.mission(row))
    finally:
        trial.manager.detach()
        trial.manager.close()
        history.close()
        graph.close()
    return ReplayRun(name, out, time.perf_counter() - t_wall, trial.payloads)


@dataclass
class _Trial:
    """One manager replaying missions one after the other, on one trial clock."""

    bus: InProcessBus
    vehicles: _Vehicles
    manager: MissionManager
    history: History
    clock: datetime = T0
    payloads: list[tuple[int, str, dict[str, Any]]] = field(default_factory=list)

    @property
    def writer(self) -> GraphWriter:
        return self.manager.writer  # its defaults: live (small) batches take the atomic load

    def mission(self, row: MissionRow) -> MissionTimes:
        """Start the mission, replay its reports, collect its timings, abort what is left of it."""
        mid = f"trial-{row.mission:02d}"
        plan, alloc = build_plan(mid, row.high, row.low, row.vehicles)
        for v in self.vehicles.received.values():
            v.clear()
        result = self.manager.start_mission(plan)
        if not result.accepted:
            raise SystemExit(f"{mid} refused: {result.explain()}")
        self.bus.pump()
        self.writer.flush()
        mt = MissionTimes(row.mission, row.actions)
        reports = _Reports(row, mid, alloc.dispatched())
        for seq, kind in enumerate(_schedule(row), 1):
            self.clock += timedelta(seconds=1)
            p = self._status(reports, seq, mt) if kind == "status" else self._vector(reports, seq)
            self.payloads.append((row.mission, kind, p))
            while self.writer.pump():
                if kind == "sv":
                    mt.graph_sv_ms += self.writer.stats.last_flush_ms
                else:
                    mt.graph_status_ms += self.writer.stats.last_flush_ms
        self.manager.persist_timings()
        _collect_timings(self.history, mid, mt)
        if self.manager.missions[mid].state.is_active:
            self.manager.abort(mid, reason="replay: end of the trial mission's reports")
            self.bus.pump()
        self.writer.flush()
        return mt

    def _status(self, reports: _Reports, seq: int, mt: MissionTimes) -> dict[str, Any]:
        """A task status report of a busy vehicle: COMPLETED where the schedule puts a next task."""
        received = self.vehicles.received
        code, completing = reports.next_status(received)
        last = received[code][-1]
        p: dict[str, Any] = {
            "vehicle": code,
            "mission": reports.mid,
            "task": last["task"],
            "status": "COMPLETED" if completing else "RUNNING",
            "time": protocol.format_time(self.clock),
            "msg_id": f"{reports.mid}-{code}-st-{seq}",
        }
        before = len(received[code])
        self.bus.publish(protocol.status_topic(code), p)
        self.bus.pump()
        mt.next_sent += len(received[code]) - before
        return p

    def _vector(self, reports: _Reports, seq: int) -> dict[str, Any]:
        """A state vector, round the vehicles; the first ``n_sal`` from the AUVs, with salinity."""
        row, k = reports.row, seq - 1
        code = row.vehicles[k % len(row.vehicles)]
        p = _vector(code, self.clock, f"{reports.mid}-{code}-sv-{seq}", k)
        if reports.sal_left:
            p["vehicle"] = code = reports.auvs[k % len(reports.auvs)]
            p["msg_id"] = f"{reports.mid}-{code}-sv-{seq}"
            p["salinity"] = 34.0 + 0.01 * (k % 50)
            reports.sal_left -= 1
        self.bus.publish(protocol.state_topic(code), p, qos=0)
        self.bus.pump()
        return p


class _Reports:
    """Which vehicle reports next in one mission: status reports round-robin over the busy vehicles,
    the completing ones on vehicles with tasks left; salinity until Table 7's count is used."""

    def __init__(self, row: MissionRow, mid: str, total_tasks: dict[str, int]) -> None:
        self.row = row
        self.mid = mid
        self.total_tasks = total_tasks
        self.completions = _spread(row.n_next, row.n_status)
        self.rr = 0
        self.sal_left = row.n_sal
        self.auvs = [v for v in row.vehicles if v != "MAROB"] or row.vehicles

    def next_status(self, received: dict[str, list[dict[str, Any]]]) -> tuple[str, bool]:
        """(codename, completing) of the next status report."""
        busy = [v for v in self.row.vehicles if received[v]]
        completing = self.completions.pop(0) if self.completions else False
        if completing:
            cands = [v for v in busy if len(received[v]) < self.total_tasks[v]]
            code = cands[self.rr % len(cands)] if cands else busy[self.rr % len(busy)]
        else:
            code = busy[self.rr % len(busy)]
        self.rr += 1
        return code, completing


def _collect_timings(history: History, mid: str, mt: MissionTimes) -> None:
    """The mission's sub-activity timings from the history into ``mt``."""
    for act in timing_report(history, mid):
        subs = {s.sub: s.total_ms for s in act.subs}
        if act.activity == "start":
            mt.start = subs
        elif act.activity == "task_report":
            mt.task, mt.n_task = subs, act.occurrences
        elif act.activity == "env_report":
            mt.env, mt.n_env = subs, act.occurrences


def _spread(k: int, n: int) -> list[bool]:
    """``n`` flags of which ``k`` are True, evenly spaced (the last report of each stretch)."""
    return [((i + 1) * k) // n > (i * k) // n for i in range(n)] if n else []


def _vector(code: str, when: datetime, msg_id: str, k: int) -> dict[str, Any]:
    return {
        "vehicle": code,
        "time": protocol.format_time(when),
        "lat": 63.44 + 0.0001 * (k % 100),
        "lon": 10.35 + 0.0001 * (k % 77),
        "depth": 0.0 if code == "MAROB" else 8.0,
        "altitude": 20.0,
        "speed": 1.5,
        "heading": float(k % 360),
        "battery": 80.0,
        "msg_id": msg_id,
    }


def seed_replay(server_http: str, folder: Path, payloads: list[tuple[int, str, dict[str, Any]]]) -> Any:
    """The same reports through the seed's architecture; returns its summed times."""
    seed = SeedArchitecture(server_http, folder)
    try:
        for mission, kind, p in payloads:
            data = json.dumps(p).encode()
            if kind == "sv":
                v = protocol.parse_state_vector(protocol.state_topic(p["vehicle"]), data)
                seed.state_vector(v, f"trial-{mission:02d}")
            else:
                seed.status(protocol.parse_task_status(protocol.status_topic(p["vehicle"]), data))
        return seed.times
    finally:
        seed.close()


# ---------------------------------------------------------------------------- main
@contextmanager
def oxigraph_server(folder: Path) -> Iterator[Any]:
    from mtrr_kg.testing.servers import find_oxigraph, start_oxigraph

    binary = find_oxigraph()
    if binary is None:
        raise SystemExit("oxigraph not found (pip install oxigraph, or give --no-server)")
    with start_oxigraph(binary, folder) as server:
        yield server


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="five missions only (smoke run)")
    parser.add_argument("--missions", type=str, help="comma-separated mission numbers (default: all 45)")
    parser.add_argument(
        "--fraction", type=float, default=0.25, help="share of each mission's reports replayed (default 0.25)"
    )
    parser.add_argument("--no-server", action="store_true", help="skip the Oxigraph server and the seed")
    parser.add_argument("--out", type=Path, help="folder for replay.md and the PNGs (quick: a temp folder)")
    args = parser.parse_args(argv)
    args.out = args.out or (QUICK_OUT if args.quick else RESULTS)
    rows = load_missions()
    if args.missions:
        wanted = {int(x) for x in args.missions.split(",")}
        rows = [r for r in rows if r.mission in wanted]
    elif args.quick:
        rows = [r for r in rows if r.mission in (1, 7, 8, 9, 27)]
    if args.quick:
        args.fraction = min(args.fraction, 0.1)
    rows = [scaled(r, args.fraction) for r in rows]
    args.out.mkdir(parents=True, exist_ok=True)
    root = Path(tempfile.mkdtemp(prefix="mtrr-bench-replay-"))
    runs: list[ReplayRun] = []
    seed_times = None
    try:
        trickle = bulk_trickle(root, 10 if args.quick else 40)
        print(f"writer trickle: {trickle}", flush=True)
        (root / "embedded").mkdir()
        runs.append(replay(f"oxigraph:{root / 'embedded' / 'graph'}", root / "embedded", rows, "embedded"))
        print(f"replay embedded: {runs[-1].wall_s:.1f} s", flush=True)
        if not args.no_server:
            (root / "server").mkdir()
            (root / "seed").mkdir()
            with oxigraph_server(root / "server") as server:
                runs.append(replay(server.url, root / "server", rows, "Oxigraph server"))
                print(f"replay server: {runs[-1].wall_s:.1f} s", flush=True)
                t = time.perf_counter()
                seed_times = seed_replay(server.http, root / "seed", runs[0].payloads)
                print(f"seed architecture: {time.perf_counter() - t:.1f} s", flush=True)
        text = report(runs, seed_times, rows, args.out, quick=args.quick or bool(args.missions))
        text += (
            "\n## The writer on a trickle (embedded graph on disk, one vector per batch)\n\n"
            + "| graph load | ms per one-vector batch |\n|---|---:|\n"
            + "".join(f"| {k} | {v:.2f} |\n" for k, v in trickle.items())
            + "\nThe engine's bulk loader forced on every one-vector batch (the writer's behaviour before "
            "it took the bulk loader only for writes of `bulk_min` entries or more) against the atomic "
            "load (what the writer now does for live batches). Under heavy disk contention the bulk call "
            "cost about 200 ms; see docs/performance.md.\n"
        )
        (args.out / "replay.md").write_text(text)
        print(text)
    finally:
        shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
