"""Mission-level adaptation: mtrr:dependsOn gating, reassignment of a failed or silent vehicle's work
(policies auto and notify), plan edits mid-mission, their provenance in the graph, and restarts."""

from __future__ import annotations

import itertools
from collections.abc import Callable, Iterator
from contextlib import ExitStack
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import pytest
from rdflib import Graph, Literal, URIRef

from mtrr_kg import vocab
from mtrr_kg.clock import Clock
from mtrr_kg.demo import run_demo
from mtrr_kg.errors import MissionError
from mtrr_kg.manager import Adaptation, MissionManager
from mtrr_kg.model import MissionState, TaskState
from mtrr_kg.queries import run_select
from mtrr_kg.sim.fleet import Faults
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, ManagerRig
from tests.conftest import EXAMPLES

FLEET = EXAMPLES / "fleet.ttl"
FIG4 = EXAMPLES / "plan-fig4.ttl"
F = "https://example.org/trondheim/fleet/"
M4 = "https://example.org/trondheim/mission/fig4/"
MTRR = vocab.MTRR_NS


class SlowClock(FakeClock):
    """Advances 10 ms per reading: strictly increasing, and vehicles stay fresh (60 s window)."""

    def __init__(self) -> None:
        super().__init__(step=timedelta(milliseconds=10))


class Rig(ManagerRig):
    def restart(
        self, adaptation: Adaptation | None = None, *, clock: Clock | None = None, **options: Any
    ) -> MissionManager:
        """A new manager with ``adaptation``, on its own SlowClock (see ManagerRig.restart)."""
        return super().restart(clock=clock or SlowClock(), adaptation=adaptation, **options)


@pytest.fixture
def make_rig(tmp_path: Path) -> Iterator[Callable[[Adaptation], Rig]]:
    with ExitStack() as stack:
        made = itertools.count()

        def make(adaptation: Adaptation) -> Rig:
            folder = tmp_path / f"rig-{next(made)}"
            return stack.enter_context(Rig.open(folder, clock=SlowClock(), adaptation=adaptation))

        yield make


def fig4_with(*triples: tuple[str, str, str]) -> Graph:
    """The fig4 plan with extra (subject, mtrr property, object) action triples."""
    g = Graph().parse(FIG4)
    for s, p, o in triples:
        g.add((URIRef(M4 + s), URIRef(MTRR + p), URIRef(M4 + o)))
    return g


def tasks_of(rig: Rig, codename: str) -> list[str]:
    return [t["task"] for t in rig.fleet[codename].tasks]


# ---------------------------------------------------------------- mtrr:dependsOn
def test_a_task_waits_for_another_vehicles_action_and_goes_when_it_completes(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    rig = make_rig("off")
    # PORTO1's survey (porto1-h2, sent as steps l2..l7) waits for NTNU's first transit.
    assert rig.manager.start_mission(fig4_with(("porto1-h2", "dependsOn", "ntnu-h1")), FLEET).accepted
    rig.bus.pump()
    rig.fleet.report("PORTO1", "COMPLETED")  # porto1-l1, the step of porto1-h1
    assert tasks_of(rig, "PORTO1") == [M4 + "porto1-l1"]  # l2 held back
    waiting = rig.of("task_waiting")
    assert len(waiting) == 1 and waiting[0].vehicle == "PORTO1"
    assert waiting[0].detail == {"task": M4 + "porto1-l2", "depends_on": [M4 + "ntnu-h1"]}
    rig.fleet.report("PORTO2", "COMPLETED")  # another vehicle's report releases nothing
    assert tasks_of(rig, "PORTO1") == [M4 + "porto1-l1"]
    rig.fleet.report("NTNU", "COMPLETED")  # ntnu-h1
    assert tasks_of(rig, "PORTO1") == [M4 + "porto1-l1", M4 + "porto1-l2"]
    assert len(rig.of("task_waiting")) == 1  # notified once


def test_a_dependency_on_a_decomposed_action_waits_for_all_its_steps(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(fig4_with(("ntnu-h2", "dependsOn", "porto2-h1")), FLEET).accepted
    rig.bus.pump()
    rig.fleet.report("NTNU", "COMPLETED")  # ntnu-h1; ntnu-h2 waits for PORTO2's l1 (its only step)
    assert tasks_of(rig, "NTNU") == [M4 + "ntnu-h1"]
    rig.fleet.report("PORTO2", "COMPLETED")
    assert tasks_of(rig, "NTNU") == [M4 + "ntnu-h1", M4 + "ntnu-h2"]


def test_a_dependency_cycle_through_the_vehicles_order_is_refused(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    rig = make_rig("off")
    # NTNU's h2 waits for PORTO1's h2, which comes after PORTO1's h1, which waits for NTNU's h3.
    plan = fig4_with(("ntnu-h2", "dependsOn", "porto1-h2"), ("porto1-h1", "dependsOn", "ntnu-h3"))
    result = rig.manager.start_mission(plan, FLEET)
    assert not result.accepted
    assert any("wait forever" in r and "ntnu-h2" in r for r in result.reasons), result.reasons
    assert rig.history.mission("fig4") is None


def test_full_mode_refuses_a_dependency_on_another_vehicle(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("off")
    result = rig.manager.start_mission(fig4_with(("porto1-h2", "dependsOn", "ntnu-h1")), FLEET, mode="full")
    assert not result.accepted
    assert any("task mode" in r for r in result.reasons), result.reasons


# ---------------------------------------------------------------- reassignment
def provenance(rig: Rig, mission: str = "fig4") -> list[dict[str, str]]:
    rows = run_select(rig.graph, "analyst/plan-changes", missionId=Literal(mission))
    return [{k: str(v) for k, v in row.items()} for row in rows]


def test_auto_reassigns_a_failed_vehicles_work_to_a_free_capable_vehicle(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    rig = make_rig("auto")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.finish("NTNU")  # NTNU (plans onboard) is free
    failed = rig.fleet.report("PORTO1", "FAILED")  # on porto1-l1: all of PORTO1's work is left
    # NTNU takes PORTO1's three high-level actions (it plans onboard: no steps), as new actions.
    reassigned = rig.of("reassigned")
    assert len(reassigned) == 1 and reassigned[0].vehicle == "NTNU"
    copies = reassigned[0].detail["copies"]
    assert sorted(copies) == [M4 + "porto1-h1", M4 + "porto1-h2", M4 + "porto1-h3"]
    sent = rig.fleet["NTNU"].tasks[-1]
    assert sent["task"] == copies[M4 + "porto1-h1"] and sent["level"] == "high" and sent["type"] == "TRANSIT"
    assert sent["params"]["depth"] == 8.0  # the original's parameters
    rig.finish("NTNU")
    rig.finish("PORTO2")
    rt = rig.manager.missions["fig4"]
    assert rt.state is MissionState.COMPLETED  # PORTO1 failed, but its work was done by NTNU
    states = rig.history.task_states("fig4")
    assert states[M4 + "porto1-l1"] is TaskState.FAILED
    assert all(states[c] is TaskState.COMPLETED for c in copies.values())
    # Provenance: one reassignment by the manager, triggered by PORTO1's FAILED report.
    rows = provenance(rig)
    assert {r["kind"] for r in rows} == {"Reassignment"}
    assert {r["agent"] for r in rows} == {MTRR + "Manager"}
    assert {r["from"] for r in rows} == {F + "PORTO1"} and {r["to"] for r in rows} == {F + "NTNU"}
    assert {r["trigger"] for r in rows} == {str(vocab.data_iri("status", "PORTO1", failed))}
    assert {(r["action"], r["original"]) for r in rows} == {(c, o) for o, c in copies.items()}
    assert rig.history.plan_changes("fig4")[0].agent == "manager"


def test_auto_waits_for_a_busy_vehicle_then_gives_it_the_work(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("auto")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.fleet.report("PORTO1", "FAILED")  # NTNU and PORTO2 are both still busy
    assert rig.of("reassigned") == []
    waiting = rig.of("reassignment_waiting")
    assert len(waiting) == 1 and waiting[0].detail["candidates"] == ["NTNU", "PORTO2"]
    rig.finish("PORTO2")  # PORTO2 is free first: it needs the steps (no onboard planner)
    reassigned = rig.of("reassigned")
    assert len(reassigned) == 1 and reassigned[0].vehicle == "PORTO2"
    assert reassigned[0].detail["level"] == "low"
    # PORTO2 gets the undone steps (all eight of PORTO1's), each a copy under a copied parent.
    assert len(reassigned[0].detail["copies"]) == 3 + 8
    assert rig.fleet["PORTO2"].tasks[-1]["level"] == "low"
    rig.finish("PORTO2")
    rig.finish("NTNU")
    assert rig.manager.missions["fig4"].state is MissionState.COMPLETED


def test_notify_proposes_and_the_operator_accepts(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("notify")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.finish("NTNU")
    rig.fleet.report("PORTO1", "FAILED")
    rig.finish("PORTO2")
    rt = rig.manager.missions["fig4"]
    assert rig.of("reassigned") == [] and rt.state is MissionState.ACTIVE  # waits for the operator
    proposed = rig.of("reassignment_proposed")[-1]
    assert proposed.vehicle == "PORTO1"
    assert proposed.detail["accept"].startswith("mtrr mission reassign fig4 PORTO1 --to ")
    assert {c["vehicle"] for c in proposed.detail["candidates"]} == {"NTNU", "PORTO2"}
    with pytest.raises(MissionError, match="MAROB is not in mission"):
        rig.manager.reassign("fig4", "PORTO1", to="MAROB")
    result = rig.manager.reassign("fig4", "PORTO1", to="NTNU")
    assert result["changes"][0]["to"] == F + "NTNU" and result["pending"] == []
    rig.finish("NTNU")
    assert rt.state is MissionState.COMPLETED
    rows = provenance(rig)
    assert {r["agent"] for r in rows} == {MTRR + "Operator"}


def test_notify_declined_lets_the_mission_end_failed(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("notify")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.fleet.report("PORTO1", "FAILED")
    rig.finish("NTNU")
    rig.finish("PORTO2")
    rt = rig.manager.missions["fig4"]
    assert rt.state is MissionState.ACTIVE
    rig.manager.reassign("fig4", "PORTO1", decline=True)
    assert rt.state is MissionState.FAILED
    assert "reassignment_declined" in rig.kinds()
    with pytest.raises(MissionError):
        rig.manager.reassign("fig4", "PORTO1")


def test_policy_off_leaves_the_work_undone(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.finish("NTNU")
    rig.fleet.report("PORTO1", "FAILED")
    rig.finish("PORTO2")
    assert rig.manager.missions["fig4"].state is MissionState.FAILED
    assert not [k for k in rig.kinds() if k.startswith("reassign")]


def test_a_reassignment_survives_a_restart(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("auto")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.finish("NTNU")
    rig.fleet.report("PORTO1", "FAILED")
    copies = rig.of("reassigned")[0].detail["copies"]
    rig.fleet.report("NTNU", "COMPLETED")  # the first copy done
    before = len(rig.fleet["NTNU"].tasks)
    m = rig.restart("auto")
    assert m.restore() == ["fig4"]
    rig.bus.pump()
    rt = m.missions["fig4"]
    ntnu = rt.by_codename("NTNU")
    assert ntnu is not None and [t.task for t in ntnu.tasks][-3:] == [
        copies[M4 + f"porto1-h{i}"] for i in (1, 2, 3)
    ]
    assert ntnu.current() is not None and ntnu.current().task == copies[M4 + "porto1-h2"]  # type: ignore[union-attr]
    assert len(rig.fleet["NTNU"].tasks) == before  # already sent before the restart: not again
    assert rt.proposals == {}  # PORTO1's work was taken: not proposed again
    rig.finish("NTNU")
    rig.finish("PORTO2")
    assert rt.state is MissionState.COMPLETED


# ---------------------------------------------------------------- plan edits
HOVER = """
@prefix mtrr: <https://w3id.org/mtrr#> .
@prefix m: <https://example.org/trondheim/mission/fig4/> .
@prefix geo: <http://www.opengis.net/ont/geosparql#> .
@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .
m:ntnu-hover a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ; mtrr:sequence 1 ;
    mtrr:target [ a geo:Geometry ; geo:asWKT "POINT(10.3550 63.4450)"^^geo:wktLiteral ] ;
    mtrr:depth "%s"^^xsd:decimal .
"""


def test_insert_after_the_current_action_is_sent_next_with_provenance(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    detail = rig.manager.edit_plan("fig4", "NTNU", "insert", after=M4 + "ntnu-h1", actions=HOVER % "10.0")
    assert detail["inserted"] == [M4 + "ntnu-hover"]
    rig.fleet.report("NTNU", "COMPLETED")  # ntnu-h1
    assert tasks_of(rig, "NTNU")[-1] == M4 + "ntnu-hover"
    assert rig.fleet["NTNU"].tasks[-1]["type"] == "TRANSIT"
    rig.finish("NTNU")
    assert tasks_of(rig, "NTNU") == [M4 + n for n in ("ntnu-h1", "ntnu-hover", "ntnu-h2", "ntnu-h3")]
    rows = provenance(rig)
    assert [(r["kind"], r["effect"], r["action"]) for r in rows] == [
        ("PlanEdit", "created", M4 + "ntnu-hover")
    ]
    assert rig.history.task_states("fig4")[M4 + "ntnu-hover"] is TaskState.COMPLETED


def test_skip_and_replace_withdraw_pending_actions(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.manager.edit_plan("fig4", "NTNU", "skip", action=M4 + "ntnu-h2")
    rig.manager.edit_plan("fig4", "NTNU", "replace", action=M4 + "ntnu-h3", actions=HOVER % "12.0")
    rig.finish("NTNU")
    assert tasks_of(rig, "NTNU") == [M4 + "ntnu-h1", M4 + "ntnu-hover"]
    states = rig.history.task_states("fig4")
    assert states[M4 + "ntnu-h2"] is TaskState.SKIPPED and states[M4 + "ntnu-h3"] is TaskState.SKIPPED
    rows = provenance(rig)
    assert ("withdrawn", M4 + "ntnu-h2") in {(r["effect"], r["action"]) for r in rows}
    revision = [r for r in rows if r["action"] == M4 + "ntnu-hover"]
    assert revision and revision[0]["original"] == M4 + "ntnu-h3"


def test_an_edit_the_shapes_refuse_changes_nothing(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    quads = rig.graph.count()
    with pytest.raises(MissionError, match="exceeds the maximum depth"):
        rig.manager.edit_plan("fig4", "NTNU", "insert", actions=HOVER % "9000.0")
    with pytest.raises(MissionError, match="already DISPATCHED"):
        rig.manager.edit_plan("fig4", "NTNU", "skip", action=M4 + "ntnu-h1")
    with pytest.raises(MissionError, match="not assigned to"):
        rig.manager.edit_plan("fig4", "NTNU", "skip", action=M4 + "porto1-h2")
    assert rig.graph.count() == quads
    assert rig.history.plan_changes("fig4") == []
    assert "plan_edited" not in rig.kinds()


def test_edits_survive_a_restart(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.manager.edit_plan("fig4", "NTNU", "insert", after=M4 + "ntnu-h1", actions=HOVER % "10.0")
    rig.manager.edit_plan("fig4", "NTNU", "skip", action=M4 + "ntnu-h3")
    m = rig.restart("off")
    m.restore()
    rig.bus.pump()
    rig.finish("NTNU")
    assert tasks_of(rig, "NTNU") == [M4 + n for n in ("ntnu-h1", "ntnu-hover", "ntnu-h2")]


# ---------------------------------------------------------------- the done-when scenario
@pytest.mark.long
def test_a_silent_auv_s_work_is_completed_by_another_with_provenance(tmp_path: Path) -> None:
    """Simulated fig4 mission: PORTO1 goes silent after 300 s; LostContact is inferred, its plan
    ends and (policy auto) its remaining work goes to the first capable vehicle free."""
    summary = run_demo(
        tmp_path / "data",
        plans=[FIG4],
        faults=Faults(silence={"PORTO1": 300.0}),
        adaptation="auto",
    )
    outcome = summary.missions[0]
    assert outcome.state == "COMPLETED", outcome
    with History(f"sqlite:///{tmp_path / 'data' / 'history.sqlite'}") as history:
        changes = history.plan_changes("fig4")
        kinds = [n.kind for n in history.notifications("fig4")]
        states = history.task_states("fig4")
    assert len(changes) >= 1 and changes[0].detail["from"] == F + "PORTO1"
    assert "reassigned" in kinds and "event_inferred" in kinds
    copies = {c for ch in changes for c in ch.detail["copies"].values()}
    assert copies and all(states[c] is TaskState.COMPLETED for c in copies)
    graph = open_graph_store(f"oxigraph:{tmp_path / 'data' / 'graph'}")
    try:
        rows = run_select(graph, "analyst/plan-changes", missionId=Literal("fig4"))
        triggers = {str(r["trigger"]) for r in rows}
        assert len(triggers) == 1
        # The trigger is the inferred LostContact event, itself derived from PORTO1's last vector.
        trigger = URIRef(triggers.pop())
        assert graph.ask(
            "PREFIX mtrr: <https://w3id.org/mtrr#> PREFIX prov: <http://www.w3.org/ns/prov#> "
            "ASK { GRAPH ?g { ?e a mtrr:LostContact ; mtrr:aboutVehicle ?v ; prov:wasDerivedFrom ?sv . "
            "?sv mtrr:reportedBy ?v } }",
            {"e": trigger, "v": URIRef(F + "PORTO1")},
        )
    finally:
        graph.close()


# ---------------------------------------------------------------- regressions (review of the adaptation code)
GEO_WKT = URIRef("http://www.opengis.net/ont/geosparql#asWKT")


def test_after_a_restart_copies_keep_their_original_targets(make_rig: Callable[[Adaptation], Rig]) -> None:
    # Blank-node geometries are named once, at start, and kept in history: a restart must not
    # rename them, or a copy made after it would point at another action's geometry.
    rig = make_rig("auto")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.finish("NTNU")
    rig.restart("auto").restore()
    rig.bus.pump()
    rig.fleet.report("NTNU", "RUNNING", task=M4 + "ntnu-h3", mission="fig4")  # heard: available
    rig.fleet.report("PORTO1", "FAILED")
    copies = rig.of("reassigned")[0].detail["copies"]
    src = Graph().parse(FIG4)
    sent = {t["task"]: t["params"].get("target") for t in rig.fleet["NTNU"].tasks}
    first = copies[M4 + "porto1-h1"]
    want = str(src.value(src.value(URIRef(M4 + "porto1-h1"), URIRef(MTRR + "target")), GEO_WKT))
    assert sent[first] == want
    for original, copy in copies.items():
        wkt = src.value(src.value(URIRef(original), URIRef(MTRR + "target")), GEO_WKT)
        rows = rig.graph.select(
            "PREFIX mtrr: <https://w3id.org/mtrr#> PREFIX geo: <http://www.opengis.net/ont/geosparql#> "
            "SELECT ?w WHERE { GRAPH ?g { ?c mtrr:target/geo:asWKT ?w } }",
            {"c": URIRef(copy)},
        )
        assert [str(r["w"]) for r in rows] == [str(wkt)], original


def test_under_off_a_restart_proposes_nothing_and_the_mission_ends(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.fleet.report("PORTO1", "FAILED")
    rig.finish("NTNU")
    m = rig.restart("off")
    m.restore()
    rig.bus.pump()
    assert m.missions["fig4"].proposals == {}
    rig.finish("PORTO2")
    assert m.missions["fig4"].state is MissionState.FAILED


def test_an_operator_abort_is_not_reassigned_after_a_restart(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("auto")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.finish("NTNU")
    rig.manager.abort("fig4", "PORTO1")
    m = rig.restart("auto")
    m.restore()
    rig.bus.pump()
    rig.finish("PORTO2")
    assert rig.of("reassigned") == []
    # PORTO1's work is undone: the mission says so (issue 13.3; it used to end COMPLETED).
    assert m.missions["fig4"].state is MissionState.PARTIAL
    assert m.missions["fig4"].summary()["vehicles"]["PORTO1"]["outcome"] == "ABORTED"


def test_a_reassignment_that_would_deadlock_its_target_is_refused(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    # NTNU's h2 waits for PORTO1's h2; giving PORTO1's work to NTNU (after its own h2, h3) would make
    # NTNU wait for itself.
    rig = make_rig("notify")
    assert rig.manager.start_mission(fig4_with(("ntnu-h2", "dependsOn", "porto1-h2")), FLEET).accepted
    rig.bus.pump()
    rig.fleet.report("PORTO1", "FAILED")
    with pytest.raises(MissionError, match="wait forever"):
        rig.manager.reassign("fig4", "PORTO1", to="NTNU")
    assert rig.history.plan_changes("fig4") == []
    assert "PORTO1" in [
        rig.manager.missions["fig4"].vehicles[i].codename for i in rig.manager.missions["fig4"].proposals
    ]


def test_a_dependency_on_a_step_is_met_when_a_planner_completes_its_action(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    rig = make_rig("auto")
    assert rig.manager.start_mission(fig4_with(("porto2-h2", "dependsOn", "porto1-l4")), FLEET).accepted
    rig.bus.pump()
    rig.finish("NTNU")
    rig.fleet.report("PORTO2", "COMPLETED")  # porto2-l1; porto2-l2 waits for porto1-l4
    rig.fleet.report("PORTO1", "FAILED")  # h1..h3 copied whole to NTNU (a planner: no step copies)
    assert tasks_of(rig, "PORTO2") == [M4 + "porto2-l1"]
    rig.finish("NTNU")
    assert tasks_of(rig, "PORTO2")[-1] == M4 + "porto2-l2"
    rig.finish("PORTO2")
    assert rig.manager.missions["fig4"].state is MissionState.COMPLETED


def test_reassign_refuses_a_vehicle_whose_plan_ended(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("notify")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.fleet.report("PORTO2", "FAILED")
    rig.fleet.report("PORTO1", "FAILED")
    with pytest.raises(MissionError, match="PORTO2 cannot take work"):
        rig.manager.reassign("fig4", "PORTO1", to="PORTO2")


def test_an_insert_may_not_touch_existing_actions(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    sneaky = (HOVER % "10.0") + "\nm:ntnu-h1 mtrr:taskType mtrr:SURVEY .\n"
    with pytest.raises(MissionError, match="ntnu-h1"):
        rig.manager.edit_plan("fig4", "NTNU", "insert", actions=sneaky)
    provenance_ttl = (HOVER % "10.0") + (
        "\n@prefix prov: <http://www.w3.org/ns/prov#> .\nm:ntnu-hover prov:wasDerivedFrom m:ntnu-h1 .\n"
    )
    with pytest.raises(MissionError, match="provenance"):
        rig.manager.edit_plan("fig4", "NTNU", "insert", actions=provenance_ttl)
    assert rig.history.plan_changes("fig4") == []


def test_edits_are_refused_in_full_mode(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET, mode="full").accepted
    with pytest.raises(MissionError, match="full mode"):
        rig.manager.edit_plan("fig4", "NTNU", "insert", actions=HOVER % "10.0")


def test_a_lost_vehicle_that_finishes_lets_the_mission_end(make_rig: Callable[[Adaptation], Rig]) -> None:
    rig = make_rig("notify")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.manager.infer()  # the contact clock starts
    rig.finish("NTNU")
    rig.finish("PORTO2")
    clock = rig.manager.clock
    assert isinstance(clock, SlowClock)
    clock.now += timedelta(seconds=300)
    rig.manager.infer()  # PORTO1 sent no state vector for 300 s: LostContact, proposal
    rt = rig.manager.missions["fig4"]
    assert F + "PORTO1" in rt.proposals
    rig.finish("PORTO1")  # it was only silent on its state topic
    assert rt.proposals == {} and "reassignment_withdrawn" in rig.kinds()
    assert rt.state is MissionState.COMPLETED


def test_a_change_the_graph_refuses_is_kept_and_written_later(
    make_rig: Callable[[Adaptation], Rig], monkeypatch: pytest.MonkeyPatch
) -> None:
    from mtrr_kg.errors import StoreError

    rig = make_rig("off")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    # The graph writer loads a change from the journal (store/writer.py): the graph refuses that.
    real_load = rig.graph.load

    def refuse(*args: object, **kwargs: object) -> int:
        raise StoreError("graph unavailable (test)")

    monkeypatch.setattr(rig.graph, "load", refuse)
    rig.manager.edit_plan("fig4", "NTNU", "insert", after=M4 + "ntnu-h1", actions=HOVER % "10.0")
    assert [c.number for c in rig.history.plan_changes("fig4")] == [1]  # recorded: it applies
    ask = "PREFIX prov: <http://www.w3.org/ns/prov#> ASK { GRAPH ?g { ?a prov:wasGeneratedBy ?c } }"
    assert not rig.graph.ask(ask, {"a": URIRef(M4 + "ntnu-hover")})
    rig.fleet.report("NTNU", "COMPLETED")
    assert tasks_of(rig, "NTNU")[-1] == M4 + "ntnu-hover"  # the vehicles follow the history
    monkeypatch.setattr(rig.graph, "load", real_load)
    rig.manager.edit_plan("fig4", "NTNU", "skip", action=M4 + "ntnu-h3")  # the next change writes both
    assert rig.graph.ask(ask, {"a": URIRef(M4 + "ntnu-hover")})
    rows = provenance(rig)
    assert {int(r["number"]) for r in rows} == {1, 2}


def test_availability_survives_a_restart(make_rig: Callable[[Adaptation], Rig]) -> None:
    # A vehicle heard from just before a restart is available after it (until its freshness window
    # passes), so a reassignment or a start need not wait for it to report again.
    rig = make_rig("auto")
    rig.manager.load_fleet(Graph().parse(FLEET))
    rig.fleet.state("NTNU")
    m = rig.restart("auto")
    m.restore()
    announced = len(rig.of("vehicle_available"))
    m.tick()
    rows = {r["codename"]: r["availability"] for r in m.fleet_list()}
    assert rows["NTNU"] == "available" and rows["PORTO1"] != "available", rows
    assert len(rig.of("vehicle_available")) == announced  # seeded, not announced again
    clock = m.clock
    assert isinstance(clock, SlowClock)
    clock.now += timedelta(seconds=120)  # past the 60 s freshness window
    m.tick()
    assert {r["codename"]: r["availability"] for r in m.fleet_list()}["NTNU"] != "available"
    assert [n.vehicle for n in rig.of("vehicle_stale")] == ["NTNU"]


# ---------------------------------------------------------------- readable copies (issue 13.14)
def test_reassigned_copies_are_named_after_their_original_and_say_so_where_listed(
    make_rig: Callable[[Adaptation], Rig],
) -> None:
    rig = make_rig("auto")
    assert rig.manager.start_mission(FIG4, FLEET).accepted
    rig.bus.pump()
    rig.finish("NTNU")
    rig.fleet.report("PORTO1", "FAILED")
    copies = rig.of("reassigned")[0].detail["copies"]
    assert copies == {M4 + f"porto1-h{i}": M4 + f"porto1-h{i}-copy-NTNU" for i in (1, 2, 3)}
    assert rig.of("reassigned")[0].detail["labels"][M4 + "porto1-h1-copy-NTNU"] == "copy of porto1-h1"
    # mission status
    ntnu = rig.manager.status("fig4")[0]["vehicles"]["NTNU"]
    assert ntnu["current"] == M4 + "porto1-h1-copy-NTNU" and ntnu["current_label"] == "copy of porto1-h1"
    # the graph's listings
    rig.manager.writer.flush()
    rows = run_select(rig.graph, "analyst/tasks-by-status", missionId=Literal("fig4"))
    labels = {str(r["action"]): str(r["label"]) for r in rows if "label" in r}
    assert labels == {c: "copy of " + o.rsplit("/", 1)[-1] for o, c in copies.items()}
    rows = run_select(rig.graph, "analyst/plan-changes", missionId=Literal("fig4"))
    assert {str(r["label"]) for r in rows if "label" in r} == {f"copy of porto1-h{i}" for i in (1, 2, 3)}


def test_a_copy_name_already_taken_gets_a_number() -> None:
    from mtrr_kg.adaptation import apply_to_graph, reassignment_change

    plan = Graph().parse(FIG4)
    made = []
    for number in (1, 2):
        change = reassignment_change(
            plan,
            mission_id="fig4",
            mission_iri=M4 + "mission",
            number=number,
            source=F + "PORTO1",
            target=F + "PORTO2",
            level="high",
            units=[(M4 + "porto1-h1", ())],
            agent="operator",
            policy="notify",
            time=datetime(2026, 12, 12, 10, 0, tzinfo=UTC),
            reason="test",
        )
        apply_to_graph(plan, change.removed, change.added)
        made += list(change.detail["copies"].values())
    assert made == [M4 + "porto1-h1-copy-PORTO2", M4 + "porto1-h1-copy-PORTO2-2"]
