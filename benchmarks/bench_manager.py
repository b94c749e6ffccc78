"""Issue 4's speed figures: mission start of the trial's largest plan, and COMPLETED → next task.

Run: ``python -m benchmarks bench_manager [--quick]``. Writes ``benchmarks/results/manager.md``.

1. **Start**: a 62-action plan over the four example vehicles (12 high-level, 50 low-level: Table 3's
   largest missions), validation included, on a manager set up as ``mtrr serve`` (embedded graph on
   disk, SQLite history WAL + synchronous=FULL). Warm: after 3 starts, the next ones are timed (each
   mission is aborted after its start so its vehicles are free). Target ≤ 40 ms (issue 20 item 4;
   the seed: 548–569 ms).
2. **COMPLETED → next task published**, in process: from just before a vehicle's COMPLETED report is
   published on the in-process bus to the manager's publication of that vehicle's next task (the
   report is parsed and decided, the task goes out, then the report is committed with the task's
   dispatch record: mtrr_kg/mission/handover.py). Each vehicle has sent a state vector after the
   start, as vehicles on a mission do. Target p99 ≤ 1 ms. Through Mosquitto:
   ``benchmarks/bench_handover.py``.

When a target is missed, the run is profiled (cProfile) and the top functions are printed.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import json
import pstats
import shutil
import statistics
import tempfile
import time
from collections.abc import Callable, Mapping
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from benchmarks.plans import build_plan
from mtrr_kg import protocol
from mtrr_kg.manager import MissionManager
from mtrr_kg.plan import read_rdf
from mtrr_kg.resources import examples_dir
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing.payloads import state_vector
from mtrr_kg.transport.inprocess import InProcessBus

RESULTS = Path(__file__).resolve().parent / "results" / "manager.md"
VEHICLES = ["NTNU", "PORTO1", "PORTO2", "MAROB"]
T0 = datetime(2026, 3, 1, 8, 0, tzinfo=UTC)
#: The 62-action start's target (median, validation included): issue 20 item 4.
START_TARGET_MS = 40.0


class StampedBus(InProcessBus):
    """The in-process bus, noting when each task message is published (codename → perf_counter)."""

    def __init__(self) -> None:
        super().__init__()
        self.keep_log = False
        self.task_sent: dict[str, float] = {}
        self.last_task: dict[str, dict[str, Any]] = {}

    def publish(
        self,
        topic: str,
        payload: Mapping[str, Any] | bytes,
        qos: int = 1,
        on_sent: Callable[[], None] | None = None,
    ) -> None:
        if topic.endswith("/tasks"):
            code = protocol.vehicle_of(topic)[0]
            self.task_sent[code] = time.perf_counter()
            if isinstance(payload, Mapping):
                self.last_task[code] = dict(payload)
        super().publish(topic, payload, qos, on_sent)


class Rig:
    def __init__(self, folder: Path) -> None:
        self.graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
        self.history = History(f"sqlite:///{folder / 'history.sqlite'}")
        self.bus = StampedBus()
        self.manager = MissionManager(self.graph, self.history, self.bus)
        self.manager.load_fleet(read_rdf(examples_dir() / "fleet.ttl"))
        self.manager.attach()
        self.n = 0
        self.clock = T0
        self.cpu_ms: list[float] = []  # process CPU time of each start (the machine may be shared)

    def close(self) -> None:
        self.manager.close()
        self.history.close()
        self.graph.close()

    def start(self) -> tuple[str, float, dict[str, float]]:
        self.n += 1
        mid = f"bench-{self.n}"
        plan, _ = build_plan(mid, 12, 50, VEHICLES)
        c0 = time.process_time()
        t0 = time.perf_counter()
        result = self.manager.start_mission(plan)
        ms = (time.perf_counter() - t0) * 1000.0
        self.cpu_ms.append((time.process_time() - c0) * 1000.0)
        if not result.accepted:
            raise SystemExit(result.explain())
        self.bus.pump()
        return mid, ms, dict(result.timings)

    def report_states(self, mid: str) -> None:
        """One state vector from each vehicle (vehicles on a mission send them at 1 Hz): a vehicle's
        first message after a silence makes it available again, a notification and a history commit
        of its own, which belongs to the vector and not to the hand-over timed after it."""
        for code in VEHICLES:
            self.clock += timedelta(milliseconds=1)
            sv = state_vector(code, time=self.clock, msg_id=f"{mid}-{code}-sv-{self.clock.timestamp()}")
            self.bus.publish(protocol.state_topic(code), sv, qos=0)
        self.bus.pump()

    def complete(self, mid: str, code: str) -> float | None:
        """Report COMPLETED for ``code``'s current task; ms until its next task was published."""
        self.clock += timedelta(seconds=1)
        task = self.bus.last_task[code]["task"]
        payload = {
            "vehicle": code,
            "mission": mid,
            "task": task,
            "status": "COMPLETED",
            "time": protocol.format_time(self.clock),
            "msg_id": f"{mid}-{code}-{self.clock.timestamp():.0f}",
        }
        before = self.bus.task_sent.get(code)
        t0 = time.perf_counter()
        self.bus.publish(protocol.status_topic(code), payload)
        self.bus.pump()
        sent = self.bus.task_sent.get(code)
        if sent is None or sent == before:
            return None  # the plan ended: nothing next
        return (sent - t0) * 1000.0

    def run_out(self, mid: str) -> list[float]:
        """Complete every vehicle's tasks until the mission ends; the handover latencies."""
        out: list[float] = []
        rt = self.manager.missions[mid]
        while rt.state.is_active:
            for vv in list(rt.vehicles.values()):
                if not vv.finished and vv.dispatched:
                    ms = self.complete(mid, vv.codename)
                    if ms is not None:
                        out.append(ms)
        self.manager.writer.flush()  # the graph catches up once, apart from the handovers
        return out


def pct(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(q * len(s)))]


def profile(fn: Callable[[], object], top: int = 14) -> str:
    prof = cProfile.Profile()
    prof.enable()
    fn()
    prof.disable()
    buf = io.StringIO()
    pstats.Stats(prof, stream=buf).sort_stats("cumulative").print_stats(top)
    lines = [ln for ln in buf.getvalue().splitlines() if ln.strip()]
    return "\n".join(lines[-(top + 1) :])


def measure(rig: Rig, starts_n: int, missions_n: int) -> dict[str, Any]:
    """Warm starts (wall and CPU ms, laps) and handover latencies on ``rig``."""
    for _ in range(3):  # warm-up: shapes, ontology, query caches
        mid, _, _ = rig.start()
        rig.manager.abort(mid)
    rig.cpu_ms.clear()
    times: list[float] = []
    laps: list[dict[str, float]] = []
    for _ in range(starts_n):
        mid, ms, lap = rig.start()
        times.append(ms)
        laps.append(lap)
        rig.manager.abort(mid)
        rig.bus.pump()
        rig.manager.writer.flush()
    cpu = list(rig.cpu_ms)
    handovers: list[float] = []
    for _ in range(missions_n):
        mid, _, _ = rig.start()
        rig.report_states(mid)
        handovers.extend(rig.run_out(mid))
    return {"start_ms": times, "start_cpu_ms": cpu, "laps": laps, "handover_ms": handovers}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0] if __doc__ else None)
    parser.add_argument("--quick", action="store_true", help="fewer repetitions")
    parser.add_argument("--out", type=Path, help="the Markdown report (quick: in a temp folder)")
    args = parser.parse_args(argv)
    args.out = args.out or (
        Path(tempfile.gettempdir()) / "mtrr-bench-quick" / "manager.md" if args.quick else RESULTS
    )
    starts_n = 5 if args.quick else 20
    missions_n = 1 if args.quick else 4
    root = Path(tempfile.mkdtemp(prefix="mtrr-bench-manager-"))
    shm = Path("/dev/shm")
    ram = Path(tempfile.mkdtemp(prefix="mtrr-bench-manager-", dir=shm if shm.is_dir() else None))
    lines: list[str] = []

    def say(text: str = "") -> None:
        print(text, flush=True)
        lines.append(text)

    results: dict[str, dict[str, Any]] = {}
    rigs = {"disk": Rig(root), "tmpfs (no fsync cost)": Rig(ram)}
    try:
        for name, rig in rigs.items():
            results[name] = measure(rig, starts_n, missions_n)
        _summary(say, results, args.quick)
        _laps(say, results)
        _profiles(say, rigs["disk"], results["disk"])
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text("\n".join(lines) + "\n")
        (args.out.with_suffix(".json")).write_text(json.dumps(results))
    finally:
        for rig in rigs.values():
            rig.close()
        shutil.rmtree(root, ignore_errors=True)
        shutil.rmtree(ram, ignore_errors=True)


def _summary(say: Callable[..., None], results: dict[str, dict[str, Any]], quick: bool) -> None:
    """The title, the set-up and the table of figures against their targets."""
    say(
        f"# Manager speed (issue 4; {'quick' if quick else 'full'} run, "
        f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC)"
    )
    say()
    say("Embedded graph (pyoxigraph) and SQLite history (WAL, synchronous=FULL), in-process bus; the")
    say("stores in a folder on disk, and the same on tmpfs (/dev/shm: an fsync costs nothing) in the")
    say("same run. CPU = the process's CPU time (time.process_time), which the other work on a shared")
    say("machine does not inflate; wall = elapsed.")
    say()
    say("| figure | stores | target | median | p95 / p99 | min / max | n | holds |")
    say("|---|---|---|---:|---:|---:|---:|---|")
    for name, r in results.items():
        t, c, h = r["start_ms"], r["start_cpu_ms"], r["handover_ms"]
        med = statistics.median(t)
        say(
            "| start, 62 actions / 4 vehicles, warm, validation included (wall) | "
            f"{name} | ≤ {START_TARGET_MS:.0f} ms | "
            f"{med:.1f} ms | p95 {pct(t, 0.95):.1f} | {min(t):.1f} / {max(t):.1f} | {len(t)} | "
            f"{'yes' if med <= START_TARGET_MS else 'no'} |"
        )
        say(
            f"| start, same (CPU) | {name} | ≤ {START_TARGET_MS:.0f} ms | {statistics.median(c):.1f} ms | "
            f"p95 {pct(c, 0.95):.1f} | {min(c):.1f} / {max(c):.1f} | {len(c)} | "
            f"{'yes' if statistics.median(c) <= START_TARGET_MS else 'no'} |"
        )
        p99 = pct(h, 0.99)
        say(
            f"| COMPLETED → next task published (wall) | {name} | p99 ≤ 1 ms | "
            f"{statistics.median(h):.3f} ms | "
            f"p99 {p99:.3f} | {min(h):.3f} / {max(h):.3f} | {len(h)} | {'yes' if p99 <= 1.0 else 'no'} |"
        )
    say()


def _laps(say: Callable[..., None], results: dict[str, dict[str, Any]]) -> None:
    """Per stores, the start's median time per sub-activity."""
    for name, r in results.items():
        laps = r["laps"]
        say(f"Start on {name}, median ms per sub-activity (the manager's own laps):")
        say()
        subs = sorted(laps[0], key=lambda k: -statistics.median(lp.get(k, 0.0) for lp in laps))
        say("| " + " | ".join(subs) + " |")
        say("|" + "---:|" * len(subs))
        say("| " + " | ".join(f"{statistics.median(lp.get(k, 0.0) for lp in laps):.1f}" for k in subs) + " |")
        say()


def _profiles(say: Callable[..., None], disk: Rig, r0: dict[str, Any]) -> None:
    """A cProfile of what missed its target on disk (a start, the handovers), if anything did."""
    if statistics.median(r0["start_ms"]) > START_TARGET_MS:

        def one_start() -> None:
            m, _, _ = disk.start()
            disk.manager.abort(m)

        say("Start missed its target; cProfile of one warm start on disk (cumulative; profiling inflates):")
        say()
        say("```")
        say(profile(one_start, 22))
        say("```")
        say()
    if pct(r0["handover_ms"], 0.99) > 1.0:
        mid, _, _ = disk.start()
        disk.report_states(mid)
        say("The handover missed its target; cProfile of one mission's COMPLETED reports on disk (the")
        say("writer is pumped apart, outside the handover):")
        say()
        rt = disk.manager.missions[mid]

        def handovers() -> None:
            while rt.state.is_active:
                for vv in list(rt.vehicles.values()):
                    if not vv.finished and vv.dispatched:
                        disk.complete(mid, vv.codename)

        say("```")
        say(profile(handovers, 22))
        say("```")
        say()


if __name__ == "__main__":
    main()
