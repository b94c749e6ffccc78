"""The demo: a simulated mission end to end, in one process, on embedded stores.

An embedded Oxigraph graph and a SQLite history in a data folder, the in-process bus, the manager and
the simulated fleet of the four trial vehicles. Each plan is started, the simulation is stepped (in
simulated time, as fast as the machine goes) until the mission is over, and a summary is returned.
The data stays in the folder for ``mtrr query`` and ``mtrr report`` afterwards (``mtrr demo`` uses
its own folder, ``./mtrr-demo``, so that a manager run later on ``./mtrr-data`` starts clean).

A mission in which nothing changes for ``stall_seconds`` of simulated time (every vehicle with work
left silent, or waiting on one that is) is aborted with a reason that says so, rather than run to
``max_sim_seconds``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from mtrr_kg import resources
from mtrr_kg.manager import Adaptation, MissionRuntime
from mtrr_kg.model import MissionState
from mtrr_kg.plan import parse_fleet, read_rdf
from mtrr_kg.sim.fleet import Faults, SimFleet
from mtrr_kg.station import Station
from mtrr_kg.transport.inprocess import InProcessBus


@dataclass
class MissionOutcome:
    mission: str
    accepted: bool
    state: str
    explanation: str
    tasks: dict[str, int] = field(default_factory=dict)  # codename → tasks completed
    sim_seconds: float = 0.0
    wall_seconds: float = 0.0
    start_timings: dict[str, float] = field(default_factory=dict)
    reason: str | None = None  # why it ended as it did (the refusal, the abort's reason), if not plain

    def why(self) -> str:
        """One line saying how the mission ended, and why when it did not complete."""
        if not self.accepted:
            return f"mission {self.mission} was refused (its reasons are printed on stdout)"
        if self.state == "COMPLETED":
            return f"mission {self.mission} completed"
        return f"mission {self.mission} ended {self.state}" + (f": {self.reason}" if self.reason else "")


@dataclass
class DemoSummary:
    data: Path
    missions: list[MissionOutcome]
    vectors_stored: int
    status_reports: int
    events: int
    notifications: int
    graph_quads: int


def default_plans() -> list[Path]:
    """The shipped plans the demo runs: the four-vehicle trial mission, then the relay."""
    ex = resources.examples_dir()
    return [ex / "plan-trial.ttl", ex / "plan-relay.ttl"]


def run_demo(
    data: Path,
    *,
    plans: Sequence[Path] | None = None,
    fleet_path: Path | None = None,
    step_seconds: float = 10.0,
    max_sim_seconds: float = 4 * 3600.0,
    on_step: Callable[[Station, SimFleet, str], None] | None = None,
    seed: int = 7,
    faults: Faults | None = None,
    adaptation: Adaptation = "auto",
    on_progress: Callable[[str], None] | None = None,
    progress_seconds: float = 600.0,
    stall_seconds: float = 3600.0,
    http: str | None = None,
    pace: float | None = None,
    on_http: Callable[[str], None] | None = None,
) -> DemoSummary:
    """Run each plan to its end with simulated vehicles; returns what happened.

    ``on_step(station, sim, mission_id)`` is called after every simulation step (the live display).
    A plan that is refused is reported as such and the demo goes on with the next one. ``faults``
    are injected into the simulated fleet (a vehicle going silent, failing tasks); ``adaptation`` is
    the manager's reassignment policy (``auto`` here: nobody is there to accept a proposal).
    ``on_progress(line)`` gets one line per phase (stores open, each start, every
    ``progress_seconds`` of simulated time, each end), for output that is not a live display.

    With ``http`` (``HOST:PORT``) the operator console is served during the demo (its URL is given to
    ``on_http`` and written to ``DATA/http.url``); ``pace`` runs the simulation at that many simulated
    seconds per real second, so a person can watch it (None: as fast as it goes).
    """
    say = on_progress or (lambda line: None)
    fleet_file = fleet_path or resources.examples_dir() / "fleet.ttl"
    fleet_graph = read_rdf(fleet_file)
    vehicles = list(parse_fleet(fleet_graph).values())
    bus = InProcessBus()
    bus.keep_log = False
    say(f"opening the stores in {data}/ (graph and history)")
    station = Station.open(bus, data=data, threaded_writer=False, adaptation=adaptation)
    # Group-commit each simulation step's state vectors (nothing acknowledges them one by one here).
    station.manager.intake_batch = 10_000
    sim = SimFleet(bus, vehicles, start_time=datetime.now(UTC), seed=seed, faults=faults)
    # The manager lives in simulated time too: report times, contact timeouts and overdue tasks
    # are then judged on the clock the vehicles report in.
    station.manager.clock = lambda: sim.now
    outcomes: list[MissionOutcome] = []
    web = None
    try:
        station.manager.load_fleet(fleet_graph)
        say(f"fleet {fleet_file.name}: {', '.join(v.codename for v in vehicles)} simulated")
        if http is not None:
            from mtrr_kg.web.server import URL_FILE, WebSettings, parse_address, serve_station

            host, port = parse_address(http)
            web = serve_station(station, WebSettings(host, port), data / URL_FILE)
            if on_http is not None:
                on_http(web.url + "/console/")
        paced = on_step if pace is None else _paced(on_step, step_seconds / pace)
        timing = _Pace(step_seconds, max_sim_seconds, progress_seconds, stall_seconds)
        for plan_path in plans or default_plans():
            outcome = _run_one(station, sim, bus, plan_path, timing, paced, say)
            say(
                outcome.why()
                if not outcome.accepted
                else f"{outcome.why()} after {outcome.sim_seconds:,.0f} s simulated "
                f"({outcome.wall_seconds:.1f} s)"
            )
            outcomes.append(outcome)
        station.writer.flush()
        history = station.history
        return DemoSummary(
            data=data,
            missions=outcomes,
            vectors_stored=history.count("state_vectors"),
            status_reports=history.count("status_reports"),
            events=history.count("events"),
            notifications=history.count("notifications"),
            graph_quads=station.graph.count(),
        )
    finally:
        if web is not None:
            web.stop()
        sim.close()
        station.close()


@dataclass(frozen=True)
class _Pace:
    step: float  # simulated seconds per step
    limit: float  # simulated seconds before a mission is aborted
    progress: float  # simulated seconds between progress lines
    stall: float  # simulated seconds without any change before a mission is aborted


def _signature(rt: MissionRuntime) -> tuple[object, ...]:
    """What changes when a mission progresses: its state and each vehicle's plan state and tasks."""
    return (
        rt.state,
        tuple(
            (vv.codename, vv.plan_state, vv.cursor, tuple(vv.states.values())) for vv in rt.vehicles.values()
        ),
    )


def _done(rt: MissionRuntime) -> tuple[int, int]:
    done = sum(1 for vv in rt.vehicles.values() for s in vv.states.values() if s.value == "COMPLETED")
    return done, sum(len(vv.tasks) for vv in rt.vehicles.values())


def _stalled(rt: MissionRuntime, sim: SimFleet, seconds: float) -> str:
    """The reason given when nothing changed for ``seconds``: who still has work, who is silent."""
    silent = {v for v, t in sim.faults.silence.items() if sim.t >= t}
    waiting = [
        f"{vv.codename} {'silent' if vv.codename in silent else 'waiting'}"
        + (f" at {cur.task.rsplit('/', 1)[-1]}" if (cur := vv.current()) else "")
        for vv in rt.vehicles.values()
        if not vv.finished
    ]
    return f"nothing changed for {seconds:,.0f} simulated seconds ({', '.join(waiting) or 'no vehicle'})"


def _paced(
    on_step: Callable[[Station, SimFleet, str], None] | None, wall_seconds: float
) -> Callable[[Station, SimFleet, str], None]:
    """``on_step`` that also waits so each simulation step lasts ``wall_seconds`` of real time."""
    last = [time.monotonic()]

    def step(station: Station, sim: SimFleet, mission_id: str) -> None:
        if on_step is not None:
            on_step(station, sim, mission_id)
        delay = wall_seconds - (time.monotonic() - last[0])
        if delay > 0:
            time.sleep(delay)
        last[0] = time.monotonic()

    return step


def _run_one(
    station: Station,
    sim: SimFleet,
    bus: InProcessBus,
    plan_path: Path,
    pace: _Pace,
    on_step: Callable[[Station, SimFleet, str], None] | None,
    say: Callable[[str], None],
) -> MissionOutcome:
    manager = station.manager
    t0 = time.perf_counter()
    sim_t0 = sim.t
    # Each mission starts with charged vehicles: the demo's missions follow one another on the same
    # simulated fleet, and the trial leaves NTNU near its reserve (it would fail the relay at once).
    sim.recharge()
    result = manager.start_mission(plan_path)
    mission_id = result.mission_id or plan_path.stem
    if not result.accepted:
        return MissionOutcome(mission_id, False, "REFUSED", result.explain(), reason=result.explain())
    rt = manager.missions[mission_id]
    done, total = _done(rt)
    say(f"mission {mission_id} started: {len(rt.vehicles)} vehicles, {total} tasks ({rt.mode} mode)")
    steps = 0
    reason: str | None = None
    last_change, signature = sim.t, _signature(rt)
    next_progress = sim_t0 + pace.progress
    while rt.state.is_active and sim.t - sim_t0 < pace.limit:
        bus.pump()
        sim.step(pace.step)
        bus.pump()
        manager.flush_intake()
        steps += 1
        if steps % 6 == 0:  # about a simulated minute per graph write: fewer, larger transactions
            station.writer.pump()
            manager.infer(flush=False)  # event rules on what just reached the graph (plume, battery…)
        if on_step is not None:
            on_step(station, sim, mission_id)
        if sim.t >= next_progress:
            next_progress += pace.progress
            done, total = _done(rt)
            say(f"mission {mission_id}: t = {sim.t - sim_t0:,.0f} s simulated, {done}/{total} tasks done")
        now_signature = _signature(rt)
        if now_signature != signature:
            last_change, signature = sim.t, now_signature
        elif sim.t - last_change >= pace.stall and rt.state.is_active:
            reason = f"demo stopped it: {_stalled(rt, sim, pace.stall)}"
            break
    bus.pump()
    station.writer.flush()
    if rt.state.is_active:
        reason = reason or f"demo time limit of {pace.limit:.0f} simulated seconds"
        manager.abort(mission_id, reason=reason)
        bus.pump()
    if reason is None and rt.state is not MissionState.COMPLETED:
        record = station.history.mission(mission_id)
        reason = record.reason if record is not None else None
    return MissionOutcome(
        mission_id,
        True,
        rt.state.value if rt.state is not MissionState.ACTIVE else "ACTIVE",
        result.explain(),
        {
            vv.codename: sum(1 for s in vv.states.values() if s.value == "COMPLETED")
            for vv in rt.vehicles.values()
        },
        sim.t - sim_t0,
        time.perf_counter() - t0,
        dict(result.timings),
        reason,
    )
