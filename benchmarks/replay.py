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
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import statistics
import tempfile
import time
from collections import defaultdict
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

from benchmarks.plans import build_plan
from benchmarks.seed_arch import SeedArchitecture
from mtrr_kg import protocol
from mtrr_kg.manager import MissionManager
from mtrr_kg.plan import read_rdf
from mtrr_kg.report import timing_report
from mtrr_kg.resources import examples_dir
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.transport.inprocess import InProcessBus

RESULTS = Path(__file__).resolve().parent / "results"
#: Smoke runs write here, never over the committed results.
QUICK_OUT = Path(tempfile.gettempdir()) / "mtrr-bench-quick"
#: The trial's Tables 3-8 as CSV, transcribed from the paper (benchmarks/data/paper/README.md).
PAPER = Path(__file__).resolve().parent / "data" / "paper"
T0 = datetime(2026, 3, 1, 8, 0, tzinfo=UTC)

# Our sub-activity → the paper's column and label, per activity.
START_COLS = [
    ("validate", "t_logplan", "Log plan (ours: validate)"),
    ("store_coordinates", "t_storecoords", "Store coordinates"),
    ("store_plan", "t_storeplan", "Store plan"),
    ("store_vehicles", "t_storeveh", "Store vehicles"),
    ("parse_vehicles", "t_parseveh", "Parse vehicles"),
    ("subscribe", "t_subsevents", "Subscribe to events"),
    ("publish_first", "t_pubaction", "Publish first actions"),
    ("other", "t_other", "Other"),
]
TASK_COLS = [
    ("vehicle_info", "t_veh", "Getting vehicle info"),
    ("store_status", "t_stostat", "Storing task status in database"),
    ("notify", "t_sendstat", "Sending task status to MMT"),
    ("next_action", "t_sendact", "Assigning next action"),
    ("other", "t_other", "Other activities"),
]


@dataclass
class MissionRow:
    mission: int
    high: int
    low: int
    vehicles: list[str]
    n_status: int
    n_next: int
    n_sv: int
    n_sal: int

    @property
    def actions(self) -> int:
        return self.high + self.low


def paper_csv(name: str) -> list[dict[str, str]]:
    with (PAPER / name).open(newline="") as f:
        return list(csv.DictReader(f))


def load_missions() -> list[MissionRow]:
    t5 = {r["mission"]: r for r in paper_csv("table5_task_reports_ms.csv")}
    t7 = {r["mission"]: r for r in paper_csv("table7_state_vectors_ms.csv")}
    out = []
    for r in paper_csv("table3_missions.csv"):
        k = r["mission"]

        def num(table: dict[str, dict[str, str]], col: str, k: str = k) -> int:
            return int(table[k][col] or 0)

        out.append(
            MissionRow(
                int(k),
                int(r["high_level_actions"]),
                int(r["low_level_actions"]),
                r["vehicles"].split(";"),
                num(t5, "n_reports"),
                num(t5, "n_actions"),
                num(t7, "n_reports"),
                num(t7, "n_reports_salinity"),
            )
        )
    return out


def scaled(row: MissionRow, fraction: float) -> MissionRow:
    """The mission with ``fraction`` of its reports (at least one of each kind it has); the
    next-action assignments are kept whole (capped by the status reports left)."""
    if fraction >= 1.0:
        return row

    def part(n: int) -> int:
        return max(1, round(n * fraction)) if n else 0

    n_status = max(part(row.n_status), row.n_next)
    return MissionRow(
        row.mission, row.high, row.low, row.vehicles, n_status, row.n_next, part(row.n_sv), part(row.n_sal)
    )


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


# ---------------------------------------------------------------------------- one replay
@dataclass
class MissionTimes:
    """What one mission cost, from history timings (ours) plus the writer's graph time."""

    mission: int
    actions: int
    start: dict[str, float] = field(default_factory=dict)  # sub → ms
    task: dict[str, float] = field(default_factory=dict)  # sub → total ms
    n_task: int = 0
    env: dict[str, float] = field(default_factory=dict)
    n_env: int = 0
    graph_sv_ms: float = 0.0  # writer time on batches following a state vector
    graph_status_ms: float = 0.0
    next_sent: int = 0


@dataclass
class ReplayRun:
    name: str
    missions: list[MissionTimes]
    wall_s: float
    payloads: list[tuple[int, str, dict[str, Any]]]  # (mission, kind, payload) in order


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
    vehicles = _Vehicles(bus)
    manager = MissionManager(graph, history, bus)
    manager.intake_batch = 1
    writer = manager.writer  # its defaults: live (small) batches take the atomic load
    manager.load_fleet(read_rdf(examples_dir() / "fleet.ttl"))
    manager.attach()
    out: list[MissionTimes] = []
    payloads: list[tuple[int, str, dict[str, Any]]] = []
    clock = T0
    t_wall = time.perf_counter()
    try:
        for row in rows:
            mid = f"trial-{row.mission:02d}"
            plan, alloc = build_plan(mid, row.high, row.low, row.vehicles)
            total_tasks = alloc.dispatched()
            for v in vehicles.received.values():
                v.clear()
            result = manager.start_mission(plan)
            if not result.accepted:
                raise SystemExit(f"{mid} refused: {result.explain()}")
            bus.pump()
            writer.flush()
            mt = MissionTimes(row.mission, row.actions)
            completions = _spread(row.n_next, row.n_status)
            rr = 0
            sal_left = row.n_sal
            auvs = [v for v in row.vehicles if v != "MAROB"] or row.vehicles
            for seq, kind in enumerate(_schedule(row), 1):
                k = seq - 1
                clock += timedelta(seconds=1)
                if kind == "status":
                    busy = [v for v in row.vehicles if vehicles.received[v]]
                    completing = completions.pop(0) if completions else False
                    if completing:
                        cands = [v for v in busy if len(vehicles.received[v]) < total_tasks[v]]
                        code = cands[rr % len(cands)] if cands else busy[rr % len(busy)]
                    else:
                        code = busy[rr % len(busy)]
                    rr += 1
                    last = vehicles.received[code][-1]
                    p: dict[str, Any] = {
                        "vehicle": code,
                        "mission": mid,
                        "task": last["task"],
                        "status": "COMPLETED" if completing else "RUNNING",
                        "time": protocol.format_time(clock),
                        "msg_id": f"{mid}-{code}-st-{seq}",
                    }
                    before = len(vehicles.received[code])
                    bus.publish(protocol.status_topic(code), p)
                    bus.pump()
                    mt.next_sent += len(vehicles.received[code]) - before
                else:
                    code = row.vehicles[k % len(row.vehicles)]
                    p = _vector(code, clock, f"{mid}-{code}-sv-{seq}", k)
                    if sal_left:
                        p["vehicle"] = code = auvs[k % len(auvs)]
                        p["msg_id"] = f"{mid}-{code}-sv-{seq}"
                        p["salinity"] = 34.0 + 0.01 * (k % 50)
                        sal_left -= 1
                    bus.publish(protocol.state_topic(code), p, qos=0)
                    bus.pump()
                payloads.append((row.mission, kind, p))
                while writer.pump():
                    if kind == "sv":
                        mt.graph_sv_ms += writer.stats.last_flush_ms
                    else:
                        mt.graph_status_ms += writer.stats.last_flush_ms
            manager.persist_timings()
            for act in timing_report(history, mid):
                subs = {s.sub: s.total_ms for s in act.subs}
                if act.activity == "start":
                    mt.start = subs
                elif act.activity == "task_report":
                    mt.task, mt.n_task = subs, act.occurrences
                elif act.activity == "env_report":
                    mt.env, mt.n_env = subs, act.occurrences
            if manager.missions[mid].state.is_active:
                manager.abort(mid, reason="replay: end of the trial mission's reports")
                bus.pump()
            writer.flush()
            out.append(mt)
    finally:
        manager.detach()
        manager.close()
        history.close()
        graph.close()
    return ReplayRun(name, out, time.perf_counter() - t_wall, payloads)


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


# ---------------------------------------------------------------------------- summaries
def _f(x: float) -> str:
    return f"{x:,.2f}"


def start_table(run: ReplayRun, paper: list[dict[str, str]]) -> tuple[list[str], list[float], list[float]]:
    """Table 4 side by side: average ms per mission start and Pareto share, paper vs ours."""
    ids = {m.mission for m in run.missions}
    prow = [r for r in paper if int(r["mission"]) in ids]
    p_avg = [statistics.fmean(float(r[col]) for r in prow) for _, col, _ in START_COLS]
    o_avg = [statistics.fmean(m.start.get(sub, 0.0) for m in run.missions) for sub, _, _ in START_COLS]
    lines = _side_by_side([lab for _, _, lab in START_COLS], p_avg, o_avg, "ms per start")
    return lines, p_avg, o_avg


def task_table(run: ReplayRun) -> tuple[list[str], list[float], list[float]]:
    """Table 6 side by side: average ms per task report (the mean of per-mission averages)."""
    t6 = paper_csv("table6_task_report_avg.csv")
    p_avg = [float(r["avg_ms"]) for r in t6[: len(TASK_COLS)]]
    ms = [m for m in run.missions if m.n_task]
    o_avg = [statistics.fmean(m.task.get(sub, 0.0) / m.n_task for m in ms) for sub, _, _ in TASK_COLS]
    return _side_by_side([lab for _, _, lab in TASK_COLS], p_avg, o_avg, "ms per report"), p_avg, o_avg


def sv_table(run: ReplayRun) -> tuple[list[str], list[float], list[float], dict[str, float]]:
    """Table 8 side by side, pooled per state vector (salinity: per vector that has it)."""
    t8 = paper_csv("table8_state_vector_avg.csv")
    p_avg = [float(r["avg_ms"]) for r in t8[:4]]
    n = sum(m.n_env for m in run.missions)
    db = sum(m.env.get("history", 0.0) for m in run.missions) / n
    graph = sum(m.graph_sv_ms for m in run.missions) / n
    sal = sum(m.env.get("salinity", 0.0) for m in run.missions) / n
    other = sum(m.env.get("other", 0.0) + m.env.get("graph", 0.0) for m in run.missions) / n
    o_avg = [db, graph, sal, other]
    labels = [
        "Storing vector in the database (ours: history commit)",
        "Storing vector in the ontology (ours: graph writer, async)",
        "Storing salinity in the ontology (ours: same node, nothing extra)",
        "Other activities",
    ]
    return _side_by_side(labels, p_avg, o_avg, "ms per vector"), p_avg, o_avg, {"db": db, "graph": graph}


def _side_by_side(labels: list[str], paper: list[float], ours: list[float], unit: str) -> list[str]:
    pt, ot = sum(paper), sum(ours)
    lines = [
        f"| activity | paper {unit} | paper share | ours {unit} | ours share |",
        "|---|---:|---:|---:|---:|",
    ]
    for lab, p, o in zip(labels, paper, ours, strict=True):
        lines.append(
            f"| {lab} | {_f(p)} | {100 * p / pt:.1f} % | {o:,.3f} | {100 * o / ot if ot else 0:.1f} % |"
        )
    lines.append(f"| **total** | **{_f(pt)}** | 100 % | **{ot:,.3f}** | 100 % |")
    return lines


def spearman(run: ReplayRun) -> tuple[float, float]:
    from scipy.stats import spearmanr

    x = [m.actions for m in run.missions]
    y = [sum(m.start.values()) for m in run.missions]
    if len(set(x)) < 2:
        return float("nan"), float("nan")
    res = spearmanr(x, y)
    return float(res.statistic), float(res.pvalue)


# ---------------------------------------------------------------------------- plots
def pareto_plot(
    path: Path, title: str, labels: list[str], paper: list[float], ours: dict[str, list[float]]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("paper (SWARMs seed)", paper), *ours.items()]
    fig, axes = plt.subplots(1, len(panels), figsize=(5.5 * len(panels), 4.8))
    for ax, (name, values) in zip(axes, panels, strict=True):
        order = sorted(range(len(values)), key=lambda i: -values[i])
        vals = [values[i] for i in order]
        total = sum(vals) or 1.0
        short = [labels[i].split(" (")[0] for i in order]
        ax.bar(range(len(vals)), vals, color="tab:blue")
        ax.set_xticks(range(len(vals)), short, rotation=40, ha="right", fontsize=7)
        ax.set_ylabel("ms (average)")
        ax.set_title(f"{name}\ntotal {total:.2f} ms", fontsize=9)
        ax2 = ax.twinx()
        cum, acc = [], 0.0
        for v in vals:
            acc += v
            cum.append(100 * acc / total)
        ax2.plot(range(len(vals)), cum, color="tab:red", marker="o")
        ax2.set_ylim(0, 105)
        ax2.set_ylabel("cumulative %")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def scatter_plot(
    path: Path, paper: list[tuple[int, float]], runs: dict[str, list[tuple[int, float]]]
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4.5))
    a1.scatter([x for x, _ in paper], [y for _, y in paper], color="tab:gray")
    a1.set_title("paper: start time vs plan length (Figure 27)")
    for name, pts in runs.items():
        a2.scatter([x for x, _ in pts], [y for _, y in pts], label=name)
    a2.set_title("ours: start time vs plan length")
    a2.legend()
    for a in (a1, a2):
        a.set_xlabel("actions in the plan")
        a.set_ylabel("mission start (ms)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


# ---------------------------------------------------------------------------- main
@contextmanager
def oxigraph_server(folder: Path) -> Iterator[Any]:
    from tests.servers import find_oxigraph, start_oxigraph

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


def report(
    runs: list[ReplayRun], seed: Any, rows: list[MissionRow], out: Path, *, quick: bool, plots: bool = True
) -> str:
    ids = {r.mission for r in rows}
    t4 = [r for r in paper_csv("table4_start_mission_ms.csv") if int(r["mission"]) in ids]
    lines: list[str] = []
    say = lines.append
    kind = "partial" if quick else "all missions"
    say(f"# Paper replay ({kind}, {len(rows)} missions, {datetime.now(UTC):%Y-%m-%d %H:%M} UTC)")
    say("")
    n_status = sum(r.n_status for r in rows)
    n_sv = sum(r.n_sv for r in rows)
    n_sal = sum(r.n_sal for r in rows)
    say(
        f"{len(rows)} missions of Table 3; {n_status:,} task status reports, {n_sv:,} state "
        f"vectors of which {n_sal:,} with salinity (Tables 5 and 7, each mission's counts scaled by the "
        f"`--fraction` given; next-action assignments kept whole). Ours: history SQLite "
        "(WAL, synchronous=FULL), "
        "one commit per report; graph writer pumped after every report. Times are the manager's own "
        "sub-activity timings (history `timings`, `report.timing_report`) and the writer's `stats`."
    )
    say("")
    say("Wall time per run: " + ", ".join(f"{r.name} {r.wall_s:.1f} s" for r in runs) + ".")
    say("")
    main_run = runs[0]
    sent = sum(m.next_sent for m in main_run.missions)
    say(f"Next tasks published on COMPLETED reports: {sent} (Table 5 implies {sum(r.n_next for r in rows)}).")
    say("")
    labels_s = [lab for _, _, lab in START_COLS]
    labels_t = [lab for _, _, lab in TASK_COLS]
    ours_s: dict[str, list[float]] = {}
    ours_t: dict[str, list[float]] = {}
    ours_v: dict[str, list[float]] = {}
    for run in runs:
        say(f"## {run.name} graph")
        say("")
        say("### Mission start (Table 4; average per mission)")
        say("")
        ls, p_s, o_s = start_table(run, t4)
        lines.extend(ls)
        ours_s[f"ours, {run.name}"] = o_s
        rho, p = spearman(run)
        say("")
        say(f"Start time against plan length: Spearman ρ = {rho:.2f} (p = {p:.1g}); paper ρ = 0.79.")
        say("")
        say("### Task status reports (Table 6; mean of per-mission averages per report)")
        say("")
        lt, p_t, o_t = task_table(run)
        lines.extend(lt)
        ours_t[f"ours, {run.name}"] = o_t
        say("")
        say("### State vectors (Table 8; pooled per vector)")
        say("")
        lv, p_v, o_v, st = sv_table(run)
        lines.extend(lv)
        ours_v[f"ours, {run.name}"] = o_v
        say("")
        ratio = 100 * st["db"] / st["graph"] if st["graph"] else float("nan")
        say(
            f"Relational vs graph storage per vector: history commit {st['db']:.3f} ms, graph writer "
            f"{st['graph']:.3f} ms: relational = **{ratio:.1f} %** of the graph's time (paper: 18.50 %, "
            "9.36 ms MySQL vs 50.61 ms Fuseki). The graph write is off the report's path (asynchronous); "
            "the report's own path is the first and last rows."
        )
        say("")
    if seed is not None:
        say("## The seed's architecture rebuilt (same reports, same server)")
        say("")
        n = max(seed.vectors, 1)
        say("| per report | SQLite INSERT + commit | SPARQL UPDATE to the server | relational / ontology |")
        say("|---|---:|---:|---:|")
        say(
            f"| state vector ({seed.vectors:,}) | {seed.sv_db_ms / n:.3f} ms | "
            f"{seed.sv_graph_ms / n:.3f} ms | "
            f"{100 * seed.sv_db_ms / seed.sv_graph_ms:.1f} % |"
        )
        if seed.salinity:
            say(
                f"| salinity, second UPDATE ({seed.salinity:,}) | – | "
                f"{seed.salinity_ms / seed.salinity:.3f} ms | – |"
            )
        m = max(seed.statuses, 1)
        say(
            f"| task status ({seed.statuses:,}) | {seed.status_db_ms / m:.3f} ms | "
            f"{seed.status_graph_ms / m:.3f} ms | "
            f"{100 * seed.status_db_ms / seed.status_graph_ms:.1f} % |"
        )
        say("")
        if len(runs) > 1:
            srv = runs[1]
            nv = sum(x.n_env for x in srv.missions)
            ours_path = sum(x.env.get("history", 0) + x.env.get("other", 0) for x in srv.missions) / nv
            seed_path = (seed.sv_db_ms + seed.sv_graph_ms + seed.salinity_ms) / n
            say(
                f"A state vector's synchronous path on the same server: seed {seed_path:.3f} ms "
                f"(commit + UPDATE + salinity UPDATE) vs ours {ours_path:.3f} ms (history commit; the "
                "graph follows in batches): "
                f"**{seed_path / ours_path:.1f}×**."
            )
            say("")
    if not plots:
        return "\n".join(lines) + "\n"
    pareto_plot(
        out / "replay_start_pareto.png",
        "Mission start: sub-activities (Table 4, Figs. 29–30)",
        labels_s,
        p_s,
        ours_s,
    )
    pareto_plot(
        out / "replay_task_pareto.png",
        "Task status report: sub-activities (Table 6, Figs. 31–33)",
        labels_t,
        p_t,
        ours_t,
    )
    labels_v = ["Store vector in database", "Store vector in ontology", "Store salinity", "Other"]
    pareto_plot(
        out / "replay_state_pareto.png",
        "State vector: sub-activities (Table 8, Figs. 34–35)",
        labels_v,
        p_v,
        ours_v,
    )
    paper_pts = []
    t3 = {int(r["mission"]): int(r["total_actions"]) for r in paper_csv("table3_missions.csv")}
    for r in t4:
        paper_pts.append((t3[int(r["mission"])], sum(float(v) for k, v in r.items() if k != "mission")))
    scatter_plot(
        out / "replay_start_vs_actions.png",
        paper_pts,
        {run.name: [(m.actions, sum(m.start.values())) for m in run.missions] for run in runs},
    )
    say("Plots: `replay_start_pareto.png`, `replay_task_pareto.png`, `replay_state_pareto.png`, "
        "`replay_start_vs_actions.png`.")  # fmt: skip
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
