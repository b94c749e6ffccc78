"""RDF ⇄ model: reading with clear errors, fleets, missions, and the round trip."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rdflib import Graph

from mtrr_kg.errors import InputError, PlanError, RdfSyntaxError
from mtrr_kg.limits import LimitExceeded
from mtrr_kg.model import Action, Mission
from mtrr_kg.plan import DEFAULT_MAX_BYTES, local_name, mission_to_graph, parse_fleet, parse_mission, read_rdf
from tests.conftest import EXAMPLES

PREFIXES = "@prefix mtrr: <https://w3id.org/mtrr#> .\n@prefix m: <https://example.org/m/> .\n"


# --- read_rdf ---------------------------------------------------------------------------------


def test_reads_a_file(tmp_path: Path) -> None:
    g = read_rdf(EXAMPLES / "plan-relay.ttl")
    assert len(g) > 20


def test_reads_text_with_a_name() -> None:
    g = read_rdf(PREFIXES + 'm:x mtrr:missionId "x" .', name="operator request r1")
    assert len(g) == 1


def test_format_follows_the_suffix(tmp_path: Path) -> None:
    path = tmp_path / "plan.nt"
    path.write_text('<https://example.org/a> <https://w3id.org/mtrr#missionId> "a" .\n')
    assert len(read_rdf(path)) == 1


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(InputError, match=r"nope\.ttl: no such file"):
        read_rdf(tmp_path / "nope.ttl")


def test_directory(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="is a directory"):
        read_rdf(tmp_path)


@pytest.mark.parametrize("text", ["", "   \n\n\t"])
def test_empty_input(tmp_path: Path, text: str) -> None:
    path = tmp_path / "empty.ttl"
    path.write_text(text)
    with pytest.raises(InputError, match=r"empty\.ttl: the input is empty"):
        read_rdf(path)


def test_comments_only(tmp_path: Path) -> None:
    path = tmp_path / "c.ttl"
    path.write_text("# nothing here\n" + PREFIXES)
    with pytest.raises(InputError, match="holds no triples"):
        read_rdf(path)


def test_malformed_turtle_names_file_line_and_parser_message(tmp_path: Path) -> None:
    path = tmp_path / "bad.ttl"
    path.write_text(PREFIXES + '\nm:a mtrr:missionId "x" .\nm:b mtrr:missionId "unterminated\n')
    with pytest.raises(RdfSyntaxError) as info:
        read_rdf(path)
    message = str(info.value)
    assert message.startswith(f"{path}, line 5: turtle syntax error:")
    assert "newline found in string literal" in message


def test_unknown_prefix(tmp_path: Path) -> None:
    path = tmp_path / "prefix.ttl"
    path.write_text(PREFIXES + "m:a nope:thing m:b .\n")
    with pytest.raises(RdfSyntaxError, match=r'prefix\.ttl, line 3: .*Prefix "nope:" not bound'):
        read_rdf(path)


def test_not_rdf(tmp_path: Path) -> None:
    path = tmp_path / "plan.ttl"
    path.write_text('{"mission": "fig4", "actions": []}\n')
    with pytest.raises(RdfSyntaxError) as info:
        read_rdf(path)
    assert "line 1" in str(info.value)
    assert info.value.hint is not None and "does not look like turtle" in info.value.hint


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "image.ttl"
    path.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\xff\xfe")
    with pytest.raises(RdfSyntaxError, match="not RDF text: invalid UTF-8"):
        read_rdf(path)


def test_malformed_rdf_xml_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "plan.rdf"
    path.write_text(
        '<?xml version="1.0"?>\n<rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">\n<oops>\n'
    )
    with pytest.raises(RdfSyntaxError, match=r"plan\.rdf, line \d+: xml syntax error"):
        read_rdf(path)


def _big_plan(path: Path, megabytes: int) -> None:
    action = (
        "m:a{i} a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ;\n"
        "    mtrr:assignedTo m:v ; mtrr:sequence {i} ;\n"
        '    mtrr:speed "1.5"^^<http://www.w3.org/2001/XMLSchema#decimal> .\nm:plan mtrr:hasAction m:a{i} .\n'
    )
    with path.open("w") as f:
        f.write(PREFIXES)
        f.write('m:mission a mtrr:Mission ; mtrr:missionId "big" ; mtrr:hasPlan m:plan .\n')
        i = 0
        while f.tell() < megabytes * 1_000_000:
            f.writelines(action.format(i=i + k) for k in range(1000))
            i += 1000


def test_a_50_mb_plan_is_refused_quickly_and_clearly(tmp_path: Path) -> None:
    path = tmp_path / "huge.ttl"
    _big_plan(path, 50)
    assert path.stat().st_size > 50_000_000 > DEFAULT_MAX_BYTES
    start = time.perf_counter()
    with pytest.raises(InputError, match=r"huge\.ttl: 5\d\.\d MB is larger than the 16\.8 MB limit"):
        read_rdf(path)
    assert time.perf_counter() - start < 1.0  # refused before reading, not after parsing


@pytest.mark.long
def test_a_large_plan_within_the_limit_parses(tmp_path: Path) -> None:
    path = tmp_path / "large.ttl"
    _big_plan(path, 2)
    g = read_rdf(path, max_triples=None)
    assert len(parse_mission(g).actions) > 5000


@pytest.mark.long
def test_the_parser_stops_at_the_triple_limit(tmp_path: Path) -> None:
    # Issue 14 item 7: memory is bounded by the triple limit, not only by the bytes.
    path = tmp_path / "large.ttl"
    _big_plan(path, 2)
    with pytest.raises(LimitExceeded, match=r"large\.ttl: more than 50000 triples") as info:
        read_rdf(path)
    assert info.value.limit == "max_plan_triples"
    with pytest.raises(LimitExceeded, match="more than 10 triples"):
        read_rdf(path, max_triples=10)


def test_text_larger_than_the_limit() -> None:
    with pytest.raises(InputError, match="larger than the"):
        read_rdf(PREFIXES + "# " + "x" * 2000, name="request", max_bytes=1000)


# --- parse_fleet --------------------------------------------------------------------------------


def test_parse_fleet() -> None:
    fleet = parse_fleet(read_rdf(EXAMPLES / "fleet.ttl"))
    assert sorted(v.codename for v in fleet.values()) == ["MAROB", "NTNU", "PORTO1", "PORTO2"]
    ntnu = fleet["https://example.org/trondheim/fleet/NTNU"]
    assert ntnu.kind == "AUV"
    assert ntnu.max_depth == 100.0
    assert ntnu.label == "Fridtjof"
    assert "https://w3id.org/mtrr#OnboardPlanning" in ntnu.capabilities
    assert fleet["https://example.org/trondheim/fleet/MAROB"].kind == "USV"


def test_parse_fleet_without_codename() -> None:
    g = read_rdf(PREFIXES + "m:v a mtrr:AUV .", name="fleet")
    with pytest.raises(PlanError, match=r"vehicle https://example.org/m/v: missing mtrr:codename"):
        parse_fleet(g)


# --- parse_mission ------------------------------------------------------------------------------


def test_parse_mission_fig4() -> None:
    mission = parse_mission(read_rdf(EXAMPLES / "plan-fig4.ttl"))
    assert mission.mission_id == "fig4"
    assert len(mission.actions) == 33
    assert len(mission.vehicles) == 3
    assert mission.area_wkt is not None and mission.area_wkt.startswith("POLYGON")
    porto1 = mission.actions_of("https://example.org/trondheim/fleet/PORTO1")
    assert [(a.level, a.sequence) for a in porto1[:4]] == [("high", 1), ("high", 2), ("high", 3), ("low", 1)]
    low = porto1[4]
    assert low.task_type == "GOTO_WAYPOINT"
    assert low.parent == "https://example.org/trondheim/mission/fig4/porto1-h2"
    assert (low.speed, low.depth, low.altitude) == (1.5, 8.0, None)
    assert low.target_wkt == "POINT(10.3650 63.4450)"


def test_no_mission() -> None:
    with pytest.raises(PlanError, match="no mtrr:Mission node"):
        parse_mission(read_rdf(PREFIXES + "m:plan a mtrr:MissionPlan .", name="p"))


def test_several_missions() -> None:
    text = PREFIXES + "m:a a mtrr:Mission . m:b a mtrr:Mission ."
    with pytest.raises(PlanError, match="2 mtrr:Mission nodes"):
        parse_mission(read_rdf(text, name="p"))


def test_action_without_task_type_is_named() -> None:
    text = PREFIXES + (
        'm:mission a mtrr:Mission ; mtrr:missionId "x" ; mtrr:hasPlan m:plan .\n'
        "m:plan mtrr:hasAction m:a1 .\nm:a1 a mtrr:HighLevelAction ; mtrr:assignedTo m:v ; mtrr:sequence 1 ."
    )
    with pytest.raises(PlanError, match=r"action https://example.org/m/a1: missing mtrr:taskType"):
        parse_mission(read_rdf(text, name="p"))


def test_non_numeric_depth_is_named() -> None:
    text = PREFIXES + (
        'm:mission a mtrr:Mission ; mtrr:missionId "x" ; mtrr:hasPlan m:plan .\n'
        "m:plan mtrr:hasAction m:a1 .\n"
        "m:a1 a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ; mtrr:assignedTo m:v ; mtrr:sequence 1 ;\n"
        '    mtrr:depth "deep" .'
    )
    with pytest.raises(
        PlanError, match=r"action https://example.org/m/a1: mtrr:depth is \"deep\", not a number"
    ):
        parse_mission(read_rdf(text, name="p"))


@pytest.mark.parametrize("name", ["plan-fig4", "plan-relay", "plan-invalid-legacy"])
def test_round_trip_of_the_examples(name: str) -> None:
    mission = parse_mission(read_rdf(EXAMPLES / f"{name}.ttl"))
    g = mission_to_graph(mission)
    assert parse_mission(g) == mission
    # and through Turtle text, as the manager stores and re-reads it
    assert parse_mission(read_rdf(g.serialize(format="turtle"), name="round trip")) == mission


_numbers = st.one_of(
    st.none(), st.floats(min_value=0, max_value=1e4, allow_nan=False).map(lambda x: round(x, 3))
)


@st.composite
def missions(draw: st.DrawFn) -> Mission:
    vehicles = [f"https://example.org/fleet/v{i}" for i in range(draw(st.integers(1, 3)))]
    actions = []
    for i in range(draw(st.integers(1, 8))):
        actions.append(
            Action(
                iri=f"https://example.org/m/a{i}",
                level=draw(st.sampled_from(["high", "low"])),
                task_type=draw(st.sampled_from(["TRANSIT", "SURVEY", "GOTO_WAYPOINT"])),
                vehicle=draw(st.sampled_from(vehicles)),
                sequence=draw(st.integers(-5, 1000)),
                target_wkt=draw(st.one_of(st.none(), st.just("POINT(10.35 63.44)"))),
                speed=draw(_numbers),
                depth=draw(_numbers),
                altitude=draw(_numbers),
                depends_on=tuple(
                    sorted({f"https://example.org/m/a{j}" for j in draw(st.lists(st.integers(0, 7)))})
                ),
            )
        )
    actions.sort(key=lambda a: (a.vehicle, a.level != "high", a.sequence, a.iri))
    return Mission(
        iri="https://example.org/m/mission",
        mission_id=draw(st.text(min_size=1, max_size=12)),
        plan_iri="https://example.org/m/plan",
        vehicles=tuple(vehicles),
        actions=tuple(actions),
        area_wkt=draw(st.one_of(st.none(), st.just("POLYGON((0 0, 1 0, 1 1, 0 0))"))),
    )


@settings(max_examples=60, deadline=None)
@given(missions())
def test_round_trip_property(mission: Mission) -> None:
    assert parse_mission(mission_to_graph(mission)) == mission


def test_local_name() -> None:
    assert local_name("https://w3id.org/mtrr#SURVEY") == "SURVEY"
    assert local_name("https://example.org/fleet/NTNU") == "NTNU"
    assert local_name("urn:x") == "urn:x"


def test_mission_to_graph_types_parameters_as_decimals() -> None:
    mission = parse_mission(read_rdf(EXAMPLES / "plan-relay.ttl"))
    g: Graph = mission_to_graph(mission)
    text = g.serialize(format="nt")
    assert '"1.5"^^<http://www.w3.org/2001/XMLSchema#decimal>' in text


def test_unknown_format() -> None:
    with pytest.raises(InputError, match="unknown RDF format 'yaml'"):
        read_rdf("x", name="request", format="yaml")
