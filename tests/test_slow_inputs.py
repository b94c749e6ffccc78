"""Slow inputs, per entry point (issue 14, item 19): ``mtrr validate``, a start and an edit, each fed
inputs at every limit (just within: it completes; just over: it is refused) in a process of its own,
with its wall time and peak memory measured (``os.wait4``).

The bounds are generous (a shared 2-core machine; clean runs take a fraction), far below what the
defects they keep closed took: 35-50 s and 2.4 GB for one start, minutes and 4 GB for one validate.
An import entry point does not exist on this branch (issue 14 names it "when it exists").
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from rdflib import Graph

from benchmarks.plans import build_plan
from mtrr_kg import limits
from tests.conftest import EXAMPLES
from tests.test_untrusted_rdf import run_measured

# Each takes seconds (whole-program runs, child processes, large inputs): not in `make check`.
pytestmark = pytest.mark.long

FLEET = str(EXAMPLES / "fleet.ttl")
FIG4 = (EXAMPLES / "plan-fig4.ttl").read_text()
#: Wall seconds and peak MB for one entry point on one input at the limits (inputs over a limit are
#: refused before the expensive work, so they get the tighter REFUSE_S).
WALL_S, REFUSE_S, RSS_MB = 240.0, 60.0, 1000


def plan_with_actions(n: int, mission_id: str = "big") -> str:
    graph, _ = build_plan(mission_id, n, 0, ["NTNU", "MAROB"])
    return graph.serialize(format="turtle")


def entry(name: str, source: Path) -> tuple[dict[str, object], float, float]:
    code, out, err, wall, rss = run_measured([sys.executable, "-m", "tests.entry_points", name, str(source)])
    assert code == 0, err
    return json.loads(out), wall, rss


def validate(path: Path) -> tuple[int, str, float, float]:
    code, out, err, wall, rss = run_measured(
        [sys.executable, "-m", "mtrr_kg", "validate", str(path), "--fleet", FLEET]
    )
    assert "Traceback" not in err, err
    return code, out + err, wall, rss


def over_limit_plans() -> dict[str, tuple[str, str]]:
    """Plans just over each limit, and the text their refusal names."""
    fig4 = FIG4.replace('mtrr:missionId "fig4"', 'mtrr:missionId "over"')
    return {
        "actions": (
            plan_with_actions(limits.DEFAULT_MAX_PLAN_ACTIONS + 1),
            "over the limit of 2000 per plan",
        ),
        "list": (
            fig4 + "m:mission mtrr:note (" + " 1" * (limits.DEFAULT_MAX_LIST_ITEMS + 1) + " ) .\n",
            "more than 1000 items",
        ),
        "triples": (
            fig4 + "".join(f"m:mission mtrr:n{i} {i} .\n" for i in range(limits.DEFAULT_MAX_PLAN_TRIPLES)),
            "more than 50000 triples",
        ),
        "bytes": (fig4 + "#" * limits.DEFAULT_MAX_PLAN_BYTES + "\n", "bytes, over the limit of 4194304"),
    }


# --- validate -------------------------------------------------------------------------------------


@pytest.mark.slow
def test_validate_a_plan_at_the_action_limit(tmp_path: Path) -> None:
    plan = tmp_path / "plan.ttl"
    plan.write_text(plan_with_actions(limits.DEFAULT_MAX_PLAN_ACTIONS))
    code, out, wall, rss = validate(plan)
    assert (code, out) == (0, "conforms: yes\n")
    assert wall < WALL_S and rss < RSS_MB, (wall, rss)


@pytest.mark.parametrize("limit", ["actions", "list", "triples"])
def test_validate_refuses_a_plan_over_a_work_limit(tmp_path: Path, limit: str) -> None:
    text, reason = over_limit_plans()[limit]
    plan = tmp_path / "plan.ttl"
    plan.write_text(text)
    code, out, wall, rss = validate(plan)
    assert code == 2 and reason in out, out
    assert wall < REFUSE_S and rss < RSS_MB, (wall, rss)


# --- start ----------------------------------------------------------------------------------------


@pytest.mark.slow
def test_start_a_plan_at_the_action_limit(tmp_path: Path) -> None:
    plan = tmp_path / "plan.ttl"
    plan.write_text(plan_with_actions(limits.DEFAULT_MAX_PLAN_ACTIONS))
    result, wall, rss = entry("start", plan)
    assert result == {"accepted": True, "reasons": []}
    assert wall < WALL_S and rss < RSS_MB, (wall, rss)


@pytest.mark.parametrize("limit", ["actions", "list", "triples", "bytes"])
def test_start_refuses_a_plan_over_a_limit(tmp_path: Path, limit: str) -> None:
    text, reason = over_limit_plans()[limit]
    plan = tmp_path / "plan.ttl"
    plan.write_text(text)
    result, wall, rss = entry("start", plan)
    assert result["accepted"] is False
    assert any(reason in r for r in result["reasons"]), result  # type: ignore[attr-defined]
    assert wall < REFUSE_S and rss < RSS_MB, (wall, rss)


# --- edit -----------------------------------------------------------------------------------------


def insert_actions(n: int) -> str:
    """``n`` high-level TRANSIT actions for NTNU to insert into fig4."""
    head = (
        "@prefix mtrr: <https://w3id.org/mtrr#> .\n"
        "@prefix m: <https://example.org/trondheim/mission/fig4/> .\n"
        "@prefix geo: <http://www.opengis.net/ont/geosparql#> .\n"
        "@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .\n"
    )
    body = "".join(
        f"m:extra-{i} a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ; mtrr:sequence {i + 1} ;\n"
        f'    mtrr:target [ a geo:Geometry ; geo:asWKT "POINT(10.3550 63.4450)"^^geo:wktLiteral ] .\n'
        for i in range(n)
    )
    return head + body


@pytest.mark.slow
def test_edit_inserting_many_actions_completes_within_bounds(tmp_path: Path) -> None:
    actions = tmp_path / "actions.ttl"
    actions.write_text(insert_actions(limits.DEFAULT_MAX_PLAN_ACTIONS // 4))
    assert len(Graph().parse(data=actions.read_text(), format="turtle")) > 0
    result, wall, rss = entry("edit", actions)
    assert result == {"accepted": True, "number": 1}, result
    assert wall < WALL_S and rss < RSS_MB, (wall, rss)


@pytest.mark.parametrize("limit", ["actions", "list"])
def test_edit_refuses_actions_over_a_limit(tmp_path: Path, limit: str) -> None:
    text = insert_actions(limits.DEFAULT_MAX_PLAN_ACTIONS + 1)
    reason = "2001 actions, over the limit of 2000"
    if limit == "list":
        text = insert_actions(1) + "m:extra-0 mtrr:note (" + " 1" * 300_000 + " ) .\n"
        reason = "more than 1000 items"
    actions = tmp_path / "actions.ttl"
    actions.write_text(text)
    result, wall, rss = entry("edit", actions)
    assert result["accepted"] is False and reason in str(result["reasons"]), result
    assert wall < REFUSE_S and rss < RSS_MB, (wall, rss)
