"""The virtual vehicle as a pure state machine, and the dispatch query over a stored plan."""

from __future__ import annotations

from pathlib import Path

import pytest
from rdflib import Graph, Literal, URIRef

from benchmarks.plans import build_plan
from mtrr_kg import vocab
from mtrr_kg.fleet import PlanState, VirtualVehicle, build_virtual_vehicles, plan_virtual_vehicles
from mtrr_kg.manager import MissionManager
from mtrr_kg.mission.start import planners
from mtrr_kg.model import Task, TaskState, Vehicle
from mtrr_kg.plan import parse_fleet, parse_mission, read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.transport.inprocess import InProcessBus
from tests.conftest import DATA, EXAMPLES

V = Vehicle("https://example.org/v/A", "A", "AUV")
VEHICLES = ("NTNU", "PORTO1", "PORTO2", "MAROB")


def _vv(n: int = 3) -> VirtualVehicle:
    tasks = [Task("m", f"t{i}", "GOTO_WAYPOINT", "low", i) for i in range(1, n + 1)]
    return VirtualVehicle("m", V, "low", tasks)


def test_tasks_go_out_one_at_a_time_and_the_plan_completes() -> None:
    vv = _vv()
    assert vv.pending_dispatch() is not None and vv.pending_dispatch().task == "t1"  # type: ignore[union-attr]
    vv.mark_dispatched()
    assert vv.pending_dispatch() is None  # already sent
    assert vv.states["t1"] is TaskState.DISPATCHED
    nxt = vv.complete_current()
    assert nxt is not None and nxt.task == "t2" and not vv.dispatched
    vv.mark_dispatched()
    vv.complete_current()
    vv.mark_dispatched()
    assert vv.complete_current() is None
    assert vv.plan_state == PlanState.COMPLETED and vv.finished and vv.current() is None


def test_ending_a_plan_skips_what_was_left_and_returns_it() -> None:
    vv = _vv(4)
    vv.mark_dispatched()
    vv.complete_current()
    vv.mark_dispatched()
    undone = vv.end(PlanState.FAILED, TaskState.FAILED)
    assert [t.task for t in undone] == ["t2", "t3", "t4"]
    assert [vv.states[f"t{i}"] for i in range(1, 5)] == [
        TaskState.COMPLETED,
        TaskState.FAILED,
        TaskState.SKIPPED,
        TaskState.SKIPPED,
    ]
    assert vv.finished and vv.pending_dispatch() is None


def test_restore_finds_the_position_from_persisted_states() -> None:
    vv = _vv(3)
    vv.restore({"t1": TaskState.COMPLETED, "t2": TaskState.DISPATCHED}, dispatched={"t1", "t2"})
    assert vv.current().task == "t2" and vv.dispatched  # type: ignore[union-attr]
    lost = _vv(3)
    lost.restore({"t1": TaskState.COMPLETED}, dispatched={"t1"})
    assert lost.pending_dispatch().task == "t2"  # type: ignore[union-attr]
    failed = _vv(3)
    failed.restore({"t1": TaskState.FAILED}, dispatched={"t1"})
    assert failed.plan_state == PlanState.FAILED


def test_dispatch_query_gives_levels_by_capability_and_order_by_parent_then_own_sequence() -> None:
    store = open_graph_store("memory:")
    plan = read_rdf(EXAMPLES / "plan-fig4.ttl")
    fleet = read_rdf(EXAMPLES / "fleet.ttl")
    mission = parse_mission(plan)
    store.add((s, p, o, vocab.mission_graph("fig4")) for s, p, o in plan)
    store.add((s, p, o, vocab.FLEET_GRAPH) for s, p, o in fleet)
    vehicles = parse_fleet(fleet)
    vvs = build_virtual_vehicles(store, "fig4", {iri: vehicles[iri] for iri in mission.vehicles})
    by_name = {vv.codename: vv for vv in vvs.values()}
    assert by_name["NTNU"].level == "high" and by_name["PORTO1"].level == "low"
    assert [t.task.rsplit("/", 1)[-1] for t in by_name["NTNU"].tasks] == ["ntnu-h1", "ntnu-h2", "ntnu-h3"]
    assert [t.task.rsplit("-", 1)[-1] for t in by_name["PORTO2"].tasks] == [f"l{i}" for i in range(1, 9)]
    assert [t.seq for t in by_name["PORTO2"].tasks] == list(range(1, 9))
    assert by_name["PORTO1"].tasks[2].type == "FOLLOW_ROW"
    assert by_name["PORTO1"].tasks[0].params["parent"].endswith("porto1-h1")


def test_capability_not_name_decides_the_level() -> None:
    """Giving PORTO1 an onboard planner makes it receive the high-level actions instead."""
    store = open_graph_store("memory:")
    plan = read_rdf(EXAMPLES / "plan-fig4.ttl")
    fleet = read_rdf(EXAMPLES / "fleet.ttl")
    porto1 = URIRef("https://example.org/trondheim/fleet/PORTO1")
    fleet.add((porto1, vocab.hasCapability, vocab.OnboardPlanning))
    store.add((s, p, o, vocab.mission_graph("fig4")) for s, p, o in plan)
    store.add((s, p, o, vocab.FLEET_GRAPH) for s, p, o in fleet)
    vehicles = parse_fleet(fleet)
    vvs = build_virtual_vehicles(store, "fig4", {str(porto1): vehicles[str(porto1)]})
    assert vvs[str(porto1)].level == "high"
    assert [t.type for t in vvs[str(porto1)].tasks] == ["TRANSIT", "SURVEY", "TRANSIT"]


def test_an_action_without_target_is_dispatched_when_others_have_one() -> None:
    """Regression: the dispatch query's OPTIONAL parameters sat in a group of their own (joined
    afterwards), so an action with no target (SAMPLE_WATER, where the vehicle is) dropped out of its
    vehicle's plan as soon as any other action of the mission had a target; that group was also
    evaluated for every action against every action (a 10,000-action start spent 23 s there)."""
    store = open_graph_store("memory:")
    plan = read_rdf(DATA / "plans" / "valid" / "dependencies-and-boundary.ttl")
    fleet = read_rdf(EXAMPLES / "fleet.ttl")
    mission = parse_mission(plan)
    store.add((s, p, o, vocab.mission_graph("valid-deps")) for s, p, o in plan)
    store.add((s, p, o, vocab.FLEET_GRAPH) for s, p, o in fleet)
    vehicles = parse_fleet(fleet)
    vvs = build_virtual_vehicles(store, "valid-deps", {iri: vehicles[iri] for iri in mission.vehicles})
    ntnu = next(vv for vv in vvs.values() if vv.codename == "NTNU")
    assert [(t.type, "target" in t.params) for t in ntnu.tasks] == [("SURVEY", True), ("SAMPLE_WATER", False)]
    assert ntnu.tasks[0].params["speed"] == 2.0 and ntnu.tasks[0].params["depth"] == 20.0


# --- the start's dispatch order, read from the stored plan (fleet.plan_virtual_vehicles) ----------


def _started(plan: Graph, fleet_path: Path, tmp: Path) -> tuple[MissionManager, str]:
    graph = open_graph_store("memory:")
    manager = MissionManager(graph, History(f"sqlite:///{tmp / 'h.sqlite'}"), InProcessBus())
    result = manager.start_mission(plan, read_rdf(fleet_path))
    assert result.accepted, result.explain()
    assert result.mission_id is not None
    return manager, result.mission_id


def _plans() -> list[tuple[str, Graph, Path]]:
    fleet = EXAMPLES / "fleet.ttl"
    out = [(p.stem, read_rdf(p), fleet) for p in sorted((DATA / "plans" / "valid").glob("*.ttl"))]
    out += [(n, read_rdf(EXAMPLES / f"{n}.ttl"), fleet) for n in ("plan-fig4", "plan-relay", "plan-trial")]
    out.append(("plan-mixed", read_rdf(EXAMPLES / "plan-mixed.ttl"), EXAMPLES / "fleet-mixed.ttl"))
    for high, low in ((12, 50), (3, 0), (40, 0), (250, 750)):
        out.append((f"bench-{high}-{low}", build_plan(f"b{high}-{low}", high, low, list(VEHICLES))[0], fleet))
    return out


@pytest.mark.parametrize(
    ("name", "plan", "fleet_path"), _plans(), ids=lambda x: x if isinstance(x, str) else ""
)
def test_the_stored_plan_gives_the_dispatch_querys_answer(
    name: str, plan: Graph, fleet_path: Path, tmp_path: Path
) -> None:
    manager, mid = _started(plan, fleet_path, tmp_path)
    rt = manager.missions[mid]
    vehicles = {iri: vv.vehicle for iri, vv in rt.vehicles.items()}
    ours = plan_virtual_vehicles(mid, rt.plan, vehicles, planners(manager.book, vehicles))
    reference = build_virtual_vehicles(manager.graph, mid, vehicles)
    assert ours is not None
    assert {i: (v.level, v.tasks, v.plan_state) for i, v in ours.items()} == {
        i: (v.level, v.tasks, v.plan_state) for i, v in reference.items()
    }
    assert any(v.tasks for v in ours.values())
    manager.close()


def test_a_plan_the_shapes_refuse_is_left_to_the_dispatch_query() -> None:
    plan = read_rdf(EXAMPLES / "plan-fig4.ttl")
    action = next(plan.subjects(vocab.RDF.type, vocab.HighLevelAction))
    plan.add((action, vocab.speed, Literal(2.5)))
    plan.add((action, vocab.speed, Literal(3.5)))  # two speeds: the query would give two rows
    fleet = parse_fleet(read_rdf(EXAMPLES / "fleet.ttl"))
    assert plan_virtual_vehicles("m", plan, fleet, set(fleet)) is None
