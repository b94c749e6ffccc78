"""Plans and fleets the protocol cannot carry, and missions that break after they were recorded
(issue 14, item 5): the shapes refuse non-finite numbers and codenames that are no MQTT topic level;
a start that fails once recorded is marked FAILED; ``restore()`` skips one bad mission, never dies."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from rdflib import Graph

from mtrr_kg import protocol
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import MissionState, Notification
from mtrr_kg.plan import read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock
from mtrr_kg.transport import InProcessBus
from mtrr_kg.validation import validate_fleet, validate_plan
from tests.conftest import EXAMPLES
from tests.reliability import FLEET, plan_text

FIG4_SPEED = 'mtrr:speed "1.5"^^xsd:decimal'


def nan_plan(mission_id: str, value: str = '"NaN"^^xsd:double') -> str:
    text = plan_text(mission_id)
    assert FIG4_SPEED in text
    return text.replace(FIG4_SPEED, f"mtrr:speed {value}", 1)


class Rig:
    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.graph = open_graph_store(f"oxigraph:{folder / 'graph'}")
        self.history = History(f"sqlite:///{folder / 'h.sqlite'}")
        self.bus = InProcessBus()
        self.manager = MissionManager(self.graph, self.history, self.bus, clock=FakeClock())
        self.notes: list[Notification] = []
        self.manager.observe(self.notes.append)

    def kinds(self, kind: str) -> list[Notification]:
        return [n for n in self.notes if n.kind == kind]

    def close(self) -> None:
        self.manager.close()
        self.history.close()
        self.graph.close()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    yield r
    r.close()


# --- the shapes ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", ['"NaN"^^xsd:double', '"INF"^^xsd:double', '"150"^^xsd:decimal'])
def test_a_speed_no_task_message_can_carry_does_not_validate(value: str) -> None:
    report = validate_plan(read_rdf(nan_plan("x", value), name="plan"), read_rdf(FLEET))
    assert not report.conforms
    assert any("mtrr:speed" in p.message for p in report.problems)


def test_a_nan_depth_does_not_validate() -> None:
    text = plan_text("x").replace('mtrr:depth "12.0"^^xsd:decimal', 'mtrr:depth "NaN"^^xsd:double', 1)
    report = validate_plan(read_rdf(text, name="plan"), read_rdf(FLEET))
    assert not report.conforms and any("NaN" in p.message for p in report.problems)


@pytest.mark.parametrize("codename", ["NT+NU", "NT#NU", "NT/NU", "NT\tNU", "N" * 129])
def test_a_codename_that_is_no_topic_level_does_not_validate(codename: str) -> None:
    text = FLEET.read_text().replace('mtrr:codename "NTNU"', f'mtrr:codename "{codename}"')
    report = validate_fleet(read_rdf(text.replace("\t", "\\t"), name="fleet"))
    assert not report.conforms and any("MQTT" in p.message for p in report.problems)
    assert validate_fleet(read_rdf(FLEET)).conforms


def test_an_infinite_contact_timeout_does_not_validate() -> None:
    text = FLEET.read_text().replace(
        'mtrr:codename "NTNU" ;', 'mtrr:codename "NTNU" ; mtrr:contactTimeout "INF"^^xsd:double ;'
    )
    assert not validate_fleet(read_rdf(text, name="fleet")).conforms


def test_a_nan_plan_is_refused_by_a_start_and_nothing_is_recorded(rig: Rig) -> None:
    result = rig.manager.start_mission(nan_plan("bad"), FLEET)
    assert not result.accepted and "NaN" in result.explain()
    assert rig.history.missions() == []


# --- a start that fails after it was recorded -----------------------------------------------------------
def _bypass_validation(monkeypatch: pytest.MonkeyPatch) -> None:
    """Let a plan the shapes refuse through (as an older mtrr-kg did), to reach the later failure."""
    import mtrr_kg.mission.start as manager_module
    import mtrr_kg.start_check as start_check_module
    from mtrr_kg.validation import validate_plan as real  # the function both modules call

    def conforming(plan: Graph, fleet: Graph, **kw: Any) -> Any:
        report = real(plan, fleet, **kw)
        object.__setattr__(report, "problems", ())
        object.__setattr__(report, "conforms", True)
        return report

    # Both the check before the lock (start_check) and the one under it (manager) are bypassed.
    monkeypatch.setattr(manager_module, "validate_plan", conforming)
    monkeypatch.setattr(start_check_module, "validate_plan", conforming)


def test_a_start_whose_dispatch_fails_is_marked_failed_and_releases_its_vehicles(
    rig: Rig, monkeypatch: pytest.MonkeyPatch
) -> None:
    _bypass_validation(monkeypatch)
    result = rig.manager.start_mission(nan_plan("bad"), FLEET)
    assert not result.accepted and "marked FAILED" in result.explain()
    rec = rig.history.mission("bad")
    assert rec is not None and rec.state is MissionState.FAILED and "JSON" in (rec.reason or "")
    assert "bad" not in rig.manager.missions
    # Its vehicles are free: a good plan with the same vehicles starts.
    monkeypatch.undo()
    assert rig.manager.start_mission(plan_text("good"), FLEET).accepted
    # Vehicles already sent a task by the failed start were told ABORT.
    aborts = {t.split("/")[2] for t, p in rig.bus.log if t.endswith("/control") and b'"bad"' in p}
    sent = {t.split("/")[2] for t, p in rig.bus.log if t.endswith("/tasks") and b'"bad"' in p}
    assert sent <= aborts and aborts, "each vehicle that may hold a task of the failed mission"


# --- restore survives one bad mission -----------------------------------------------------------------
def test_restore_skips_a_mission_it_cannot_restore_and_restores_the_others(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    first = Rig(tmp_path)
    assert first.manager.start_mission(plan_text("good"), FLEET).accepted
    # A mission recorded ACTIVE with a NaN speed, as an older mtrr-kg left it: its restore fails on
    # the first dispatch (JSON cannot carry NaN).
    _bypass_validation(monkeypatch)
    import mtrr_kg.recovery as recovery_module

    monkeypatch.setattr(recovery_module, "fail_recorded_start", lambda m, mid, exc: "kept ACTIVE")
    # Its own vehicles (renamed copies of the fleet), so that the good mission keeps its own.
    fleet2 = re.sub(r'(fleet:|mtrr:codename ")(NTNU|PORTO1|PORTO2|MAROB)\b', r"\1X\2", FLEET.read_text())
    plan2 = re.sub(r"fleet:(NTNU|PORTO1|PORTO2|MAROB)\b", r"fleet:X\1", nan_plan("bad"))
    first.manager.start_mission(plan2, fleet2)
    monkeypatch.undo()
    rec = first.history.mission("bad")
    assert rec is not None and rec.state is MissionState.ACTIVE
    first.close()

    second = Rig(tmp_path)
    try:
        restored = second.manager.restore()  # raised ValueError (NaN) for every restart before
        assert restored == ["good"]
        failed = second.kinds("mission_restore_failed")
        assert [n.mission for n in failed] == ["bad"] and "JSON" in failed[0].detail["reason"]
        assert "bad" not in second.manager.missions
        assert second.manager.status("good")[0]["state"] == "ACTIVE"
        # The vehicles of the skipped mission are not held by it.
        assert all(mid != "bad" for mid in second.manager._vehicle_mission.values())
    finally:
        second.close()


def test_examples_still_validate() -> None:
    fleet = read_rdf(EXAMPLES / "fleet.ttl")
    assert validate_fleet(fleet).conforms
    for name in ("plan-fig4.ttl", "plan-relay.ttl", "plan-trial.ttl"):
        assert validate_plan(read_rdf(EXAMPLES / name), fleet).conforms, name
    assert protocol.MAX_CODENAME_LENGTH == 128
