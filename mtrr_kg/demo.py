"""The demo: a simulated mission end to end, in one process, on embedded stores.

An embedded Oxigraph graph and a SQLite history in a data folder, the in-process bus, the manager and
the simulated fleet of the four trial vehicles. Each plan is started, the simulation is stepped (in
simulated time, as fast as the machine goes) until the mission is over, and a summary is returned.
The data stays in the folder for ``mtrr query`` and ``mtrr report`` afterwards.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path

from mtrr_kg import resources
from mtrr_kg.manager import Adaptation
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
    http: str | None = None,
    pace: float | None = None,
    on_http: Callable[[str], None] | None = None,
) -> DemoSummary:
    """Run each plan to its end with simulated vehicles; returns what happened.

    ``on_step(station, sim, mission_id)`` is called after every simulation step (the live display).
    A plan that is refused is reported as such and the demo goes on with the next one. ``faults``
    are injected into the simulated fleet (a vehicle going silent, failing tasks); ``adaptation`` is
    the manager's reassignment policy (``auto`` here: nobody is there to accept a proposal).

    With ``http`` (``HOST:PORT``) the operator console is served during the demo (its URL is given to
    ``on_http`` and written to ``DATA/http.url``); ``pace`` runs the simulation at that many simulated
    seconds per real second, so a person can watch it (None: as fast as it goes).
    """
    fleet_file = fleet_path or resources.examples_dir() / "fleet.ttl"
    fleet_graph = read_rdf(fleet_file)
    vehicles = list(parse_fleet(fleet_graph).values())
    bus = InProcessBus()
    bus.keep_log = False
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
        if http is not None:
            from mtrr_kg.web.server import URL_FILE, WebSettings, parse_address, serve_station

            host, port = parse_address(http)
            web = serve_station(station, WebSettings(host, port), data / URL_FILE)
            if on_http is not None:
                on_http(web.url + "/console/")
        paced = on_step if pace is None else _paced(on_step, step_seconds / pace)
        for plan_path in plans or default_plans():
            outcomes.append(_run_one(station, sim, bus, plan_path, step_seconds, max_sim_seconds, paced))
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
    step_seconds: float,
    max_sim_seconds: float,
    on_step: Callable[[Station, SimFleet, str], None] | None,
) -> MissionOutcome:
    manager = station.manager
    t0 = time.perf_counter()
    sim_t0 = sim.t
    result = manager.start_mission(plan_path)
    mission_id = result.mission_id or plan_path.stem
    if not result.accepted:
        return MissionOutcome(mission_id, False, "REFUSED", result.explain())
    rt = manager.missions[mission_id]
    steps = 0
    while rt.state.is_active and sim.t - sim_t0 < max_sim_seconds:
        bus.pump()
        sim.step(step_seconds)
        bus.pump()
        manager.flush_intake()
        steps += 1
        if steps % 6 == 0:  # about a simulated minute per graph write: fewer, larger transactions
            station.writer.pump()
            manager.infer(flush=False)  # event rules on what just reached the graph (plume, battery…)
        if on_step is not None:
            on_step(station, sim, mission_id)
    bus.pump()
    station.writer.flush()
    if rt.state.is_active:
        manager.abort(mission_id, reason=f"demo time limit of {max_sim_seconds:.0f} simulated seconds")
        bus.pump()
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
    )
