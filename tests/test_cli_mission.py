"""`mtrr mission …` against a running `mtrr serve` over a real Mosquitto, as an operator meets it:
refusals explained as `mtrr validate` explains them (issue 13.4)."""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from tests.conftest import DATA, EXAMPLES
from tests.mosquitto import mosquitto  # noqa: F401  (fixture)
from tests.test_serve import MTRR, Serve, _env, serve  # noqa: F401  (fixture)

pytestmark = pytest.mark.real

FLEET = str(EXAMPLES / "fleet.ttl")
FIG4 = "https://example.org/trondheim/mission/fig4/"


def _validate(serve: Serve, *args: str) -> tuple[int, list[str]]:  # noqa: F811
    """`mtrr validate ARGS`: its exit code and problem lines (text format) without their bullet."""
    out = subprocess.run(
        [*MTRR, "validate", *args], env=_env(serve.data), capture_output=True, text=True, timeout=60
    )
    return out.returncode, [line[2:] for line in out.stdout.splitlines() if line.startswith("- ")]


def test_start_and_edit_refusals_explain_as_validate_does(serve: Serve, tmp_path: Path) -> None:  # noqa: F811
    too_deep = str(DATA / "plans" / "too-deep.ttl")
    code, expected = _validate(serve, too_deep, "--fleet", FLEET)
    assert code == 1 and expected and all("action https://" in p for p in expected), expected
    refused = serve.mtrr("mission", "start", too_deep, "--fleet", FLEET)
    assert refused.returncode == 1
    for problem in expected:  # word for word, action name included
        assert problem in refused.stdout + refused.stderr, (problem, refused.stdout, refused.stderr)

    # An edit is refused with the line `mtrr validate` gives the plan as it would be after it.
    assert serve.mtrr("mission", "start", str(EXAMPLES / "plan-fig4.ttl"), "--fleet", FLEET).returncode == 0
    extra = (
        "@prefix mtrr: <https://w3id.org/mtrr#> . @prefix m: <" + FIG4 + "> .\n"
        "@prefix fleet: <https://example.org/trondheim/fleet/> .\n"
        "@prefix geo: <http://www.opengis.net/ont/geosparql#> .\n"
        "@prefix xsd: <http://www.w3.org/2001/XMLSchema#> .\n"
        "m:ntnu-extra a mtrr:HighLevelAction ; mtrr:taskType mtrr:TRANSIT ; mtrr:sequence 1 ;\n"
        '  mtrr:target [ a geo:Geometry ; geo:asWKT "POINT(10.3550 63.4450)"^^geo:wktLiteral ] ;\n'
        '  mtrr:depth "9000.0"^^xsd:decimal .\n'
    )
    insert = tmp_path / "deep.ttl"
    insert.write_text(extra)
    after = tmp_path / "fig4-after.ttl"  # what the plan would be: fig4 with the action given to NTNU
    after.write_text(
        (EXAMPLES / "plan-fig4.ttl").read_text()
        + "\n"
        + extra.replace("mtrr:sequence 1", "mtrr:sequence 9 ; mtrr:assignedTo fleet:NTNU")
        + f"<{FIG4}plan> mtrr:hasAction <{FIG4}ntnu-extra> .\n"
    )
    expected = [p for p in _validate(serve, str(after), "--fleet", FLEET)[1] if "9000" in p]
    assert len(expected) == 1 and "ntnu-extra" in expected[0], expected
    edited = serve.mtrr("mission", "edit", "fig4", "NTNU", "--insert", str(insert))
    assert edited.returncode == 1
    assert expected[0] in edited.stderr, (expected[0], edited.stderr)
