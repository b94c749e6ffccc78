"""``mtrr validate``: exit codes 0/1/2, output formats, and one clear line (never a traceback) for
unreadable input."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from rdflib import Graph, Literal

from mtrr_kg.cli import main
from mtrr_kg.vocab import RDF, SH
from tests.conftest import EXAMPLES

FLEET = str(EXAMPLES / "fleet.ttl")


def run(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, ["validate", *args])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.exception
    return result.exit_code, result.stdout, result.stderr


@pytest.mark.parametrize("name", ["plan-fig4", "plan-relay"])
def test_conforming_plan_exits_0(name: str) -> None:
    code, out, err = run(str(EXAMPLES / f"{name}.ttl"), "--fleet", FLEET)
    assert (code, out, err) == (0, "conforms: yes\n", "")


def test_non_conforming_plan_exits_1_and_explains() -> None:
    code, out, _ = run(str(EXAMPLES / "plan-invalid-legacy.ttl"), "--fleet", FLEET)
    assert code == 1
    assert out.splitlines() == [
        "conforms: no (1 problem)",
        "- action https://example.org/trondheim/mission/bad-legacy/a1 (SURVEY, PORTO1): "
        "PORTO1 has no onboard planner and this action has no low-level actions",
    ]


def test_json_format() -> None:
    code, out, _ = run(str(EXAMPLES / "plan-invalid-legacy.ttl"), "--fleet", FLEET, "--format", "json")
    assert code == 1
    data = json.loads(out)
    assert data["conforms"] is False and data["problems"][0]["vehicle"] == "PORTO1"


def test_turtle_format_is_a_shacl_report() -> None:
    code, out, _ = run(str(EXAMPLES / "plan-fig4.ttl"), "--fleet", FLEET, "--format", "turtle")
    assert code == 0
    g = Graph().parse(data=out, format="turtle")
    assert (None, SH.conforms, Literal(True)) in g
    assert len(list(g.subjects(RDF.type, SH.ValidationReport))) == 1


def test_fleet_from_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MTRR_FLEET", FLEET)
    code, _, _ = run(str(EXAMPLES / "plan-relay.ttl"))
    assert code == 0


@pytest.mark.parametrize("name", ["plan-relay.ttl", "plan-fig4.ttl", "plan-trial.ttl"])
def test_without_fleet_one_message_says_to_give_it(name: str) -> None:
    """Issue 13 item 5: no vehicle description at all is one message (exit 2), not a problem per
    action (36 for fig4)."""
    code, out, err = run(str(EXAMPLES / name))
    assert code == 2
    assert out == ""
    assert err.count("\n") == 1 and "mtrr: error: " in err and "no description of its vehicles" in err
    assert "--fleet" in err and "NTNU" in err


def test_without_fleet_a_plan_that_describes_its_vehicles_is_validated(tmp_path: Path) -> None:
    relay = (EXAMPLES / "plan-relay.ttl").read_text()
    fleet = (EXAMPLES / "fleet.ttl").read_text()
    described = tmp_path / "described.ttl"
    described.write_text(relay + "\n" + fleet)
    assert run(str(described))[:2] == (0, "conforms: yes\n")
    # Only MAROB described: validated, and NTNU is the problem (not the one-line message).
    partly = tmp_path / "partly.ttl"
    partly.write_text(
        relay
        + "\n"
        + fleet.split("fleet:MAROB")[0].split("fleet:NTNU")[0]
        + "fleet:MAROB"
        + fleet.split("fleet:MAROB")[1]
    )
    code, out, err = run(str(partly))
    assert code == 1 and err == ""
    assert "NTNU" in out and "a vehicle described in the fleet" in out


@pytest.mark.parametrize(
    ("content", "expected"),
    [
        (None, "no such file"),
        ("", "the input is empty"),
        (
            '@prefix m: <https://example.org/> .\nm:a m:b m:c .\nm:d m:e "oops\n',
            "line 3: turtle syntax error: newline",
        ),
        (
            "@prefix m: <https://example.org/> .\nm:a nope:b m:c .\n",
            'line 2: turtle syntax error: Prefix "nope:" not bound',
        ),
        ("<html><body>not a plan</body></html>\n", "line 1: turtle syntax error"),
    ],
    ids=["missing", "empty", "malformed", "unknown-prefix", "not-rdf"],
)
def test_unreadable_plan_exits_2_with_one_line(tmp_path: Path, content: str | None, expected: str) -> None:
    path = tmp_path / "plan.ttl"
    if content is not None:
        path.write_text(content)
    code, out, err = run(str(path), "--fleet", FLEET)
    assert code == 2
    assert out == ""
    assert err.startswith(f"mtrr: error: {path}")
    assert expected in err
    assert "Traceback" not in err


def test_unreadable_fleet_exits_2(tmp_path: Path) -> None:
    code, _, err = run(str(EXAMPLES / "plan-fig4.ttl"), "--fleet", str(tmp_path / "missing.ttl"))
    assert code == 2 and "missing.ttl: no such file" in err


def test_bad_format_option_is_a_usage_error() -> None:
    code, _, err = run(str(EXAMPLES / "plan-fig4.ttl"), "--format", "xml")
    assert code == 2 and "Invalid value for '--format'" in err


def test_help_documents_exit_codes() -> None:
    result = CliRunner().invoke(main, ["validate", "--help"])
    assert result.exit_code == 0
    assert "0 conforms, 1 does not conform, 2 an input could not be read" in result.output


@pytest.mark.parametrize(
    ("original", "bad", "problem"),
    [
        ("mtrr:sequence 1 ;", 'mtrr:sequence "1x"^^xsd:integer ;', "[value 1x]"),
        ('mtrr:speed "1.5"^^xsd:decimal', 'mtrr:speed "12,0"^^xsd:decimal', "12,0"),
    ],
    ids=["integer", "decimal"],
)
def test_ill_typed_literal_gives_the_verdict_without_a_traceback(
    tmp_path: Path, original: str, bad: str, problem: str
) -> None:
    # Issue 14 item 14. A real process: rdflib's warning reaches stderr through logging's last-resort
    # handler, which the in-process runner does not show.
    text = (EXAMPLES / "plan-fig4.ttl").read_text()
    assert original in text
    plan = tmp_path / "plan.ttl"
    plan.write_text(text.replace(original, bad, 1))
    done = subprocess.run(
        [sys.executable, "-m", "mtrr_kg", "validate", str(plan), "--fleet", FLEET],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1, done.stderr
    assert problem in done.stdout
    assert done.stderr == ""
