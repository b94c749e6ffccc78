"""Fuzzing (hypothesis): malformed reports, mutated plans and odd query parameters. Each gets a clear
error; a running manager keeps serving after each; a refused input writes nothing (history counts and
the graph's quad count unchanged)."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mtrr_kg import protocol
from mtrr_kg.cli import main as cli_main
from mtrr_kg.errors import MessageError, MtrrError
from mtrr_kg.limits import Limits
from mtrr_kg.manager import MissionManager
from mtrr_kg.model import Notification
from mtrr_kg.queries import run_select
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.testing import FakeClock, state_vector
from mtrr_kg.transport import InProcessBus
from tests.conftest import EXAMPLES
from tests.reliability import FLEET, figure, plan_text, size

REPORTS = size(150, 8_000)
VALIDATE_RUNS: list[int] = []
PLANS = size(15, 400)
VALIDATES = size(5, 100)
QUERIES = size(60, 1_500)


def fuzz_settings(n: int) -> settings:
    return settings(
        max_examples=n,
        deadline=None,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
    )


class Running:
    """One manager for the whole module, with a mission started (so task reports have a target)."""

    def __init__(self, folder: Path) -> None:
        self.graph = open_graph_store("memory:")
        self.history = History(f"sqlite:///{folder / 'h.sqlite'}")
        self.bus = InProcessBus()
        self.manager = MissionManager(self.graph, self.history, self.bus, clock=FakeClock())
        self.manager.set_limits(Limits(max_report_rate=0))
        self.notes: list[Notification] = []
        self.manager.observe(self.notes.append)
        self.manager.attach()
        result = self.manager.start_mission(plan_text("fuzz"), FLEET)
        assert result.accepted
        self.cases = 0
        self.valid = 0

    def counts(self) -> tuple[int, ...]:
        self.manager.flush_intake()
        self.manager.writer.flush()
        h = self.history
        tables = ("state_vectors", "status_reports", "events", "missions", "dispatches", "task_states")
        return (*(h.count(t) for t in tables), self.graph.count())

    def serving(self) -> None:
        """A valid vector is still taken: the manager did not die."""
        self.valid += 1
        before = self.history.count("state_vectors")
        self.bus.publish(protocol.state_topic("NTNU"), valid_vector(f"alive-{self.valid}"), qos=0)
        self.bus.pump()
        self.manager.flush_intake()
        assert self.history.count("state_vectors") == before + 1


@pytest.fixture(scope="module")
def running(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Running]:
    r = Running(tmp_path_factory.mktemp("fuzz"))
    yield r
    figure("fuzz.cases_on_a_running_manager", r.cases)
    figure("fuzz.mtrr_validate_cases", len(VALIDATE_RUNS))
    r.history.close()
    r.graph.close()


def valid_vector(msg_id: str) -> dict[str, Any]:
    return state_vector("NTNU", time="2026-12-12T10:00:00Z", msg_id=msg_id)


BASES = {
    "state": valid_vector("base"),
    "task_status": {
        "vehicle": "NTNU",
        "mission": "fuzz",
        "task": "https://example.org/x",
        "status": "RUNNING",
        "time": "2026-12-12T10:00:00Z",
        "msg_id": "base",
    },
    "events": {
        "vehicle": "NTNU",
        "time": "2026-12-12T10:00:00Z",
        "type": "LOW_BATTERY",
        "severity": "warning",
        "description": "x",
        "msg_id": "base",
    },
}

odd_text = st.one_of(
    st.text(max_size=40),
    st.sampled_from(["", "\u0000", "\ud800", "\u202e", "\U0010ffff", "😈" * 50, "x" * 70_000, "\n\r\t"]),
)
odd_number = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 2**64, -(2**63)]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(),
)


def deep(n: int) -> Any:
    value: Any = 1
    for _ in range(n):
        value = {"a": [value]}
    return value


odd_value = st.one_of(
    odd_text,
    odd_number,
    st.none(),
    st.booleans(),
    st.lists(st.integers(), max_size=3),
    st.builds(deep, st.integers(10, 200)),
    st.dictionaries(st.text(max_size=5), st.integers(), max_size=3),
)


@st.composite
def mutated_report(draw: st.DrawFn) -> tuple[str, bytes]:
    kind = draw(st.sampled_from(sorted(BASES)))
    obj = dict(BASES[kind])
    obj["msg_id"] = f"f{draw(st.integers(0, 10**9))}"
    for _ in range(draw(st.integers(1, 3))):
        field = draw(st.sampled_from([*sorted(obj), "extra"]))
        action = draw(st.sampled_from(["drop", "replace", "replace"]))
        if action == "drop":
            obj.pop(field, None)
        else:
            obj[field] = draw(odd_value)
    codename = draw(st.sampled_from(["NTNU", "PORTO1", "B"]))
    topic = f"mtrr/vehicles/{codename}/{kind}"
    form = draw(st.sampled_from(["json", "json", "bytes", "truncated"]))
    if form == "bytes":
        return topic, draw(st.binary(max_size=200))
    try:
        text = json.dumps(obj, allow_nan=True)
    except (ValueError, RecursionError):
        text = "{"
    if form == "truncated":
        text = text[: draw(st.integers(0, max(0, len(text) - 1)))]
    return topic, text.encode("utf-8", "surrogatepass")


def parses(topic: str, payload: bytes) -> bool:
    kind = topic.rsplit("/", 1)[1]
    parse = {
        "state": protocol.parse_state_vector,
        "task_status": protocol.parse_task_status,
        "events": protocol.parse_event,
    }[kind]
    try:
        parse(topic, payload)
    except MessageError as exc:
        assert str(exc), "a refusal says why"
        return False
    return True


@pytest.mark.slow
@fuzz_settings(REPORTS)
@given(case=mutated_report())
def test_malformed_reports_are_refused_cleanly_and_write_nothing(
    running: Running, case: tuple[str, bytes]
) -> None:
    topic, payload = case
    running.cases += 1
    before = running.counts()
    kinds = ("message_refused", "limit_exceeded", "report_unregistered")
    refused_before = sum(1 for n in running.notes if n.kind in kinds)
    running.bus.publish(topic, payload, qos=1)
    running.bus.pump()  # a handler that raised would propagate here
    refused = sum(1 for n in running.notes if n.kind in kinds)
    if protocol.vehicle_of(topic)[0] not in running.manager.codename_iris:
        # An unregistered vehicle ("B") is refused before parsing, valid or not (mtrr_kg/gate.py):
        # nothing written, one notification per burst of such refusals.
        assert running.counts() == before, "a report of an unregistered vehicle wrote something"
        assert refused in (refused_before, refused_before + 1)
    elif len(payload) > running.manager.limits.max_message_bytes:
        # Oversized: refused before parsing, one limit_exceeded per burst of them (mtrr_kg/gate.py).
        assert running.counts() == before, "an oversized report wrote something"
        assert refused in (refused_before, refused_before + 1)
    elif not parses(topic, payload):
        assert running.counts() == before, "a refused report wrote something"
        assert refused == refused_before + 1
    if running.cases % 50 == 0:
        running.serving()


@st.composite
def mutated_plan(draw: st.DrawFn) -> str:
    text = plan_text("fuzzplan")
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(text)))
        op = draw(st.sampled_from(["delete", "insert", "replace_token", "duplicate"]))
        if op == "delete":
            text = text[:i] + text[i + draw(st.integers(1, 40)) :]
        elif op == "insert":
            text = (
                text[:i]
                + draw(
                    st.sampled_from(
                        [
                            '"',
                            "<",
                            ">",
                            "}",
                            ";",
                            ".",
                            "\\",
                            "\u0000",
                            "@prefix",
                            "DROP ALL",
                            "😈",
                            "[",
                            "(",
                            "^^",
                        ]
                    )
                )
                + text[i:]
            )
        elif op == "replace_token":
            old = draw(
                st.sampled_from(
                    [
                        "mtrr:sequence 1",
                        "fleet:NTNU",
                        "mtrr:TRANSIT",
                        "geo:asWKT",
                        "mtrr:HighLevelAction",
                        "xsd:decimal",
                        "a mtrr:Mission",
                    ]
                )
            )
            text = text.replace(
                old,
                draw(st.sampled_from(["", "mtrr:sequence -1", "fleet:NOBODY", '"x"', "mtrr:Nothing", "<>"])),
                1,
            )
        else:
            j = draw(st.integers(i, min(len(text), i + 400)))
            text = text[:j] + text[i:j] + text[j:]
    return text


@pytest.mark.slow
@fuzz_settings(PLANS)
@given(plan=mutated_plan())
def test_mutated_plans_are_refused_with_reasons_and_write_nothing(running: Running, plan: str) -> None:
    running.cases += 1
    before = running.counts()
    try:
        result = running.manager.start_mission(plan, None)
    except MtrrError as exc:
        assert str(exc)
        assert running.counts() == before
        return
    if not result.accepted:
        assert result.reasons and all(r for r in result.reasons)
        assert running.counts() == before, "a refused plan wrote something"
    else:
        running.manager.abort(str(result.mission_id))  # frees the vehicles for the next cases
    running.serving()


@pytest.mark.slow
@fuzz_settings(VALIDATES)
@given(plan=mutated_plan())
def test_mtrr_validate_answers_every_mutated_plan_with_an_exit_code(tmp_path: Path, plan: str) -> None:
    VALIDATE_RUNS.append(1)
    path = tmp_path / "plan.ttl"
    path.write_text(plan, encoding="utf-8", errors="surrogatepass")
    result = CliRunner().invoke(cli_main, ["validate", str(path), "--fleet", str(FLEET)])
    assert result.exit_code in (0, 1, 2), result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output


@pytest.mark.slow
@fuzz_settings(QUERIES)
@given(
    name_param=st.sampled_from(
        [
            ("analyst/tasks-by-status", "state"),
            ("analyst/mission-events", "missionId"),
            ("analyst/salinity-above", "threshold"),
            ("analyst/vehicle-track", "vehicle"),
        ]
    ),
    value=st.one_of(odd_text, odd_number.map(str)),
)
def test_odd_query_parameters_bind_or_are_refused(
    running: Running, name_param: tuple[str, str], value: str
) -> None:
    name, param = name_param
    running.cases += 1
    before = running.graph.count()
    args: dict[str, object] = {param: value}
    if name == "analyst/vehicle-track":
        args.update(start="2026-01-01T00:00:00Z", end="2027-01-01T00:00:00Z")
    try:
        run_select(running.graph, name, **args)
    except MtrrError as exc:
        assert str(exc)
    assert running.graph.count() == before


def test_a_lone_surrogate_parameter_is_a_query_error(running: Running) -> None:
    # Regression: it reached the store's driver and raised UnicodeEncodeError (found by the fuzzer).
    with pytest.raises(MtrrError, match="not valid UTF-8"):
        run_select(running.graph, "analyst/tasks-by-status", state="\ud800")


def test_a_lone_surrogate_escape_in_a_report_is_refused_and_writes_nothing(running: Running) -> None:
    # Regression (found by the long fuzz run): "\ud800" is valid JSON but no store can hold it; it
    # failed inside the history driver, leaving the report neither stored nor cleanly refused.
    event = dict(BASES["events"], msg_id="\\ud800")
    payload = json.dumps(event).replace("\\\\ud800", "\\ud800").encode()
    with pytest.raises(MessageError, match="lone surrogate"):
        protocol.parse_event(protocol.events_topic("NTNU"), payload)
    before = running.counts()
    running.bus.publish(protocol.events_topic("NTNU"), payload, qos=1)
    running.bus.pump()
    assert running.counts() == before
    assert running.notes[-1].kind == "message_refused"


def test_a_plan_with_an_iri_rdflib_lets_through_is_an_input_error(running: Running) -> None:
    # Regression (found by the long fuzz run): a space inside <...> passed rdflib's parser and failed
    # in the SHACL-SPARQL step with a bare ValueError.
    plan = plan_text("badiri").replace("fleet:NTNU ;", "< https://example.org/trondheim/fleet/NTNU> ;", 1)
    before = running.counts()
    try:
        result = running.manager.start_mission(plan, None)
    except MtrrError as exc:
        assert "invalid IRI" in str(exc)
    else:
        assert not result.accepted
    assert running.counts() == before


@pytest.mark.parametrize(
    ("find", "replace", "message"),
    [
        # rdflib accepts a literal as predicate inside [ ... ] (found by the long fuzz run: TypeError)
        ('geo:asWKT "POINT', '"x" "POINT', "invalid triple"),
        # a datatype IRI with a backslash (found by the long fuzz run: bare ValueError)
        ("^^geo:wktLiteral", "^^<https://example.org/a\\\\b>", "invalid literal"),
    ],
)
def test_mtrr_validate_refuses_rdf_rdflib_lets_through_with_exit_2(
    tmp_path: Path, find: str, replace: str, message: str
) -> None:
    text = (EXAMPLES / "plan-fig4.ttl").read_text(encoding="utf-8")
    assert find in text
    path = tmp_path / "plan.ttl"
    path.write_text(text.replace(find, replace, 1), encoding="utf-8")
    result = CliRunner().invoke(cli_main, ["validate", str(path), "--fleet", str(FLEET)])
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output
