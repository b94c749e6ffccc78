"""Locates the ontology, shapes and queries, whether installed from a wheel or run from a checkout.

In a wheel they live under ``mtrr_kg/resources/`` (copied at build time, see pyproject.toml); in a
source checkout (editable install, tests) they are the top-level folders beside the package.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

_PACKAGE_DIR = Path(__file__).resolve().parent


@cache
def resource_root() -> Path:
    """The folder that holds ``ontology/``, ``shapes/`` and ``queries/``."""
    installed = _PACKAGE_DIR / "resources"
    if (installed / "ontology").is_dir():
        return installed
    checkout = _PACKAGE_DIR.parent
    if (checkout / "ontology").is_dir():
        return checkout
    raise FileNotFoundError(
        f"mtrr-kg resources not found under {installed} or {checkout}: the installation is incomplete"
    )


def ontology_dir() -> Path:
    return resource_root() / "ontology"


def shapes_dir() -> Path:
    return resource_root() / "shapes"


def queries_dir() -> Path:
    return resource_root() / "queries"


def examples_dir() -> Path:
    """The example fleet and plans (the four trial vehicles; valid and invalid plans)."""
    return resource_root() / "examples"
