"""``mtrr demo`` as a new user meets it (issue 13 items 1, 11, 12, 15): its own data folder, progress
lines off a terminal, a reason on every non-zero exit, a refusal told as text, tables within 80
columns."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from mtrr_kg.cli import main
from tests.conftest import EXAMPLES

# Each takes seconds (whole-program runs, child processes, large inputs): not in `make check`.
pytestmark = pytest.mark.long


def mtrr(*args: str) -> tuple[int, str, str]:
    result = CliRunner().invoke(main, list(args), env={"COLUMNS": "80"}, catch_exceptions=False)
    return result.exit_code, result.stdout, result.stderr


def test_a_refused_plan_is_told_as_text_not_a_broken_table(tmp_path: Path) -> None:
    code, out, err = mtrr(
        "demo", "--plan", str(EXAMPLES / "plan-invalid-legacy.ttl"), "--data", str(tmp_path)
    )
    assert code == 1
    assert "mission 'bad-legacy' refused" in out
    assert "PORTO1 has no onboard planner" in out
    assert "┏" not in out and "start of mission" not in out  # no table without a started mission
    assert "mtrr: error: mission bad-legacy was refused" in err


def test_relay_in_its_own_folder_with_progress_lines_and_tables_within_80_columns(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    code, out, err = mtrr("demo", "--plan", str(EXAMPLES / "plan-relay.ttl"))
    assert code == 0, err
    # Its own folder, not the ./mtrr-data that `mtrr serve` uses by default.
    assert (tmp_path / "mtrr-demo" / "graph").is_dir() and not (tmp_path / "mtrr-data").exists()
    assert "--data mtrr-demo" in out
    lines = err.splitlines()
    assert lines[0] == "mtrr demo: opening the stores in mtrr-demo/ (graph and history)"
    assert "mtrr demo: mission relay started: 2 vehicles, 6 tasks (task mode)" in lines
    assert any(line.startswith("mtrr demo: mission relay: t = 600 s simulated, ") for line in lines)
    assert any(line.startswith("mtrr demo: mission relay completed after ") for line in lines)
    # Tables fit 80 columns, and no header is cut to a letter and an ellipsis.
    assert "…" not in out
    assert max(len(line) for line in out.splitlines() if "│" in line or "┃" in line) <= 80
    for header in ("mission", "state", "simulated", "sub-activity", "validate", "availability"):
        assert header in out


def test_a_mission_that_cannot_finish_is_stopped_and_the_exit_says_why(tmp_path: Path) -> None:
    code, _, err = mtrr(
        "demo", "--plan", str(EXAMPLES / "plan-relay.ttl"), "--silence", "NTNU:300", "--data", str(tmp_path)
    )
    assert code == 1
    error = [line for line in err.splitlines() if line.startswith("mtrr: error: ")]
    assert len(error) == 1
    assert (
        "mission relay ended ABORTED: demo stopped it: nothing changed for 3,600 simulated seconds"
        in error[0]
    )
    assert "NTNU silent" in error[0]


def test_make_demo_says_what_each_phase_does() -> None:
    """Issue 13 item 11: `make demo` on a fresh clone prints a line per phase (create, pip, install,
    demo) rather than a silent minute. Dry run: nothing is executed."""
    import shutil
    import subprocess

    from tests.conftest import REPO

    if shutil.which("make") is None:
        pytest.skip("make is not installed")
    out = subprocess.run(
        ["make", "-n", "-B", "demo"], cwd=REPO, capture_output=True, text=True, check=True
    ).stdout
    phases = [line for line in out.splitlines() if line.startswith('echo "make: ')]
    assert [p.split('"')[1].split(" ")[1] for p in phases] == ["[1/3]", "[2/3]", "[3/3]", ".venv", "running"]
