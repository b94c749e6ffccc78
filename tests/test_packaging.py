"""The ontology, shapes, queries and examples ship inside the wheel: an installed copy run from
another directory finds them (no source checkout needed)."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.conftest import REPO

# Each takes seconds (whole-program runs, child processes, large inputs): not in `make check`.
pytestmark = pytest.mark.long


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--quiet", "--no-deps", "--wheel-dir", str(out), str(REPO)],
        check=True,
        capture_output=True,
    )
    (found,) = out.glob("mtrr_kg-*.whl")
    return found


def test_wheel_contains_the_model_and_the_queries(wheel: Path) -> None:
    names = set(zipfile.ZipFile(wheel).namelist())
    assert "mtrr_kg/resources/ontology/mtrr.ttl" in names
    assert any(n.startswith("mtrr_kg/resources/shapes/") and n.endswith(".ttl") for n in names)
    assert "mtrr_kg/resources/queries/dispatch/vehicle-plans.rq" in names
    assert "mtrr_kg/resources/examples/fleet.ttl" in names
    # The operator console's page and scripts (Leaflet itself comes from the xstatic-leaflet package).
    for name in ("console.html", "console.js", "console.css"):
        assert f"mtrr_kg/web/static/{name}" in names


def test_installed_wheel_validates_from_another_directory(wheel: Path, tmp_path: Path) -> None:
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--target", str(target), str(wheel)],
        check=True,
        capture_output=True,
    )
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    # Only the installed copy is importable: the checkout is not on the path from there.
    env = {**os.environ, "PYTHONPATH": str(target)}
    probe = subprocess.run(
        [sys.executable, "-c", "import mtrr_kg.resources as r; print(r.resource_root())"],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
        check=True,
    )
    assert probe.stdout.strip().startswith(str(target))
    fig4 = target / "mtrr_kg/resources/examples/plan-fig4.ttl"
    fleet = target / "mtrr_kg/resources/examples/fleet.ttl"
    ok = subprocess.run(
        [sys.executable, "-m", "mtrr_kg", "validate", str(fig4), "--fleet", str(fleet)],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
    )
    assert ok.returncode == 0, ok.stdout + ok.stderr
    bad = subprocess.run(
        [
            sys.executable,
            "-m",
            "mtrr_kg",
            "validate",
            str(fig4.with_name("plan-invalid-legacy.ttl")),
            "--fleet",
            str(fleet),
        ],
        cwd=elsewhere,
        env=env,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 1 and "PORTO1" in bad.stdout
