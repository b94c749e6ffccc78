"""Plans in and out of the tools operators already use: QGroundControl (``.plan``) and Neptus
(``.nmisz``/``.nmis``).

The entry points:

- :func:`import_plan` / :func:`load_plan`: a foreign file (path or bytes) → a plan graph in our
  vocabulary, with its import provenance (PROV); the format is detected from the name or content;
- :func:`export_qgc_plan` / :func:`export_neptus_mission`: a plan graph → a file those tools open.

Everything a file cannot say in our terms is either refused (one :class:`~mtrr_kg.errors.InputError`
naming every item, plan and node) or, with ``skip_unsupported``, left out and listed in the notes.
Nothing here reaches the network: XML is parsed without DTDs or entities (:mod:`.safexml`).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from rdflib import Graph

from mtrr_kg.errors import InputError
from mtrr_kg.interchange.common import build_plan_graph, resolve_vehicles
from mtrr_kg.interchange.neptus import read_neptus
from mtrr_kg.interchange.neptus_export import export_neptus
from mtrr_kg.interchange.planread import vehicle_codenames, vehicle_plan
from mtrr_kg.interchange.qgc import read_qgc
from mtrr_kg.interchange.qgc_export import export_qgc
from mtrr_kg.plan import parse_fleet

__all__ = [
    "FORMATS",
    "ImportResult",
    "detect_format",
    "export_neptus_mission",
    "export_qgc_plan",
    "fleet_codenames",
    "import_plan",
    "is_foreign_plan",
    "load_plan",
    "parse_vehicle_map",
]

#: Largest foreign plan file read (the corpus' largest is 61 kB unzipped).
MAX_BYTES = 16 * 1024 * 1024
FORMATS = ("qgc", "neptus")
_SUFFIXES = {".plan": "qgc", ".nmisz": "neptus", ".nmis": "neptus"}


@dataclass(frozen=True)
class ImportResult:
    """The plan graph of an import, its mission id, and notes on what was converted or left out."""

    graph: Graph
    mission_id: str
    notes: tuple[str, ...] = field(default_factory=tuple)


def is_foreign_plan(filename: str) -> bool:
    """True when ``filename``'s suffix is one of the imported formats (``.plan``, ``.nmisz``, ``.nmis``)."""
    return Path(filename).suffix.lower() in _SUFFIXES


def detect_format(data: bytes, filename: str | None = None) -> str:
    """``"qgc"`` or ``"neptus"``: by the file name's suffix, else by the content (JSON, zip, XML).

    Raises:
        InputError: neither tells.
    """
    if filename is not None and Path(filename).suffix.lower() in _SUFFIXES:
        return _SUFFIXES[Path(filename).suffix.lower()]
    head = data.lstrip()[:64]
    if head.startswith(b"{"):
        return "qgc"
    if data.startswith(b"PK") or head.startswith(b"<"):
        return "neptus"
    raise InputError(
        f"{filename or 'the input'}: neither a QGroundControl plan (JSON) nor a Neptus mission (zip or XML)"
    )


def fleet_codenames(fleet: Graph) -> dict[str, str]:
    """Codename → IRI of the vehicles of a fleet graph."""
    return {v.codename: iri for iri, v in parse_fleet(fleet).items()}


def parse_vehicle_map(pairs: Sequence[str]) -> dict[str, str]:
    """``["lauv-noptilus-1=PORTO1", …]`` → Neptus id → codename; InputError naming a bad pair."""
    mapping: dict[str, str] = {}
    for pair in pairs:
        neptus_id, sep, codename = pair.partition("=")
        neptus_id, codename = neptus_id.strip(), codename.strip()
        if not sep or not neptus_id or not codename:
            raise InputError(f"--vehicle {pair!r}: write NEPTUS_ID=CODENAME (e.g. lauv-noptilus-1=PORTO1)")
        if neptus_id in mapping:
            raise InputError(f"--vehicle {neptus_id} is mapped twice")
        mapping[neptus_id] = codename
    return mapping


def _read(source: Path | bytes, filename: str | None) -> tuple[bytes, str]:
    if isinstance(source, bytes):
        if len(source) > MAX_BYTES:
            raise InputError(
                f"{filename or 'the upload'}: {len(source)} bytes is over the {MAX_BYTES} byte limit"
            )
        return source, filename or "upload"
    path = Path(source)
    try:
        if path.stat().st_size > MAX_BYTES:
            raise InputError(f"{path}: {path.stat().st_size} bytes is over the {MAX_BYTES} byte limit")
        return path.read_bytes(), filename or str(path)
    except FileNotFoundError:
        raise InputError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a directory, not a plan file") from None
    except OSError as exc:
        raise InputError(f"{path}: cannot be read: {exc.strerror or exc}") from None


def _default_mission_id(label: str) -> str:
    stem = Path(label).name.split(".")[0]
    return re.sub(r"[^A-Za-z0-9._-]+", "-", stem).strip("-") or "imported"


def import_plan(
    source: Path | bytes,
    filename: str | None = None,
    *,
    vehicles: Sequence[str] | Mapping[str, str],
    fleet: Mapping[str, str] | Graph | None = None,
    mission_id: str | None = None,
    plans: Sequence[str] = (),
    rpm_per_mps: float | None = None,
    skip_unsupported: bool = False,
    format: str | None = None,
) -> ImportResult:
    """Import a QGroundControl or Neptus plan file as a plan graph.

    Args:
        source: a path, or the file's bytes (then ``filename`` names it in messages and detection).
        vehicles: for a QGroundControl plan, one codename (a one-element sequence); for Neptus, a
            mapping Neptus vehicle id → codename (or ``"ID=CODENAME"`` strings).
        fleet: codename → IRI, or a fleet graph, to name vehicles by their fleet IRIs; without it
            vehicle IRIs are minted (and a note says so).
        mission_id: default: the file name's stem.
        plans: Neptus plan ids to import (default: every plan of a mapped vehicle).
        rpm_per_mps: converts Neptus speeds in RPM (RPM per m/s); without it, RPM is refused.
        skip_unsupported: leave out (and list) what cannot be imported instead of refusing.
        format: ``"qgc"`` or ``"neptus"``; default: detected.

    Raises:
        InputError: unreadable or malformed input, or refusals (each named); see the readers.
    """
    data, label = _read(source, filename)
    fmt = format or detect_format(data, label)
    mid = mission_id or _default_mission_id(label)
    iris = fleet_codenames(fleet) if isinstance(fleet, Graph) else fleet
    if fmt == "qgc":
        codes = list(vehicles.values()) if isinstance(vehicles, Mapping) else list(vehicles)
        if len(codes) != 1 or "=" in codes[0]:
            raise InputError(
                f"{label}: a QGroundControl plan is for one vehicle: give one --vehicle CODENAME"
            )
        imported = read_qgc(data, label, codes[0], mission_id=mid, skip_unsupported=skip_unsupported)
    elif fmt == "neptus":
        mapping = dict(vehicles) if isinstance(vehicles, Mapping) else parse_vehicle_map(vehicles)
        imported = read_neptus(
            data,
            label,
            mapping,
            mission_id=mid,
            plans=plans,
            rpm_per_mps=rpm_per_mps,
            skip_unsupported=skip_unsupported,
        )
    else:
        raise InputError(f"unknown plan format {fmt!r} (known: {', '.join(FORMATS)})")
    codenames = [c for c, legs in imported.legs.items() if legs]
    if not codenames:
        skipped = "".join(f"\n  - {n}" for n in imported.notes)
        raise InputError(f"{label}: nothing left to import: no action for any vehicle{skipped}")
    vehicle_iris, notes = resolve_vehicles(codenames, iris)
    graph = build_plan_graph(imported, vehicle_iris)
    return ImportResult(graph=graph, mission_id=mid, notes=(*imported.notes, *notes))


def load_plan(
    source: Path | bytes,
    filename: str | None = None,
    *,
    vehicles: Sequence[str] | Mapping[str, str],
    fleet: Mapping[str, str] | Graph | None = None,
    mission_id: str | None = None,
    plans: Sequence[str] = (),
    rpm_per_mps: float | None = None,
    skip_unsupported: bool = False,
) -> Graph:
    """The plan graph of a QGroundControl or Neptus file (see :func:`import_plan`, same arguments),
    for callers that only need the graph, e.g. the console's upload; raises InputError."""
    return import_plan(
        source,
        filename,
        vehicles=vehicles,
        fleet=fleet,
        mission_id=mission_id,
        plans=plans,
        rpm_per_mps=rpm_per_mps,
        skip_unsupported=skip_unsupported,
    ).graph


def _one_mission(graph: Graph, mission_id: str) -> None:
    from mtrr_kg.plan import parse_mission

    found = parse_mission(graph).mission_id
    if found != mission_id:
        raise InputError(f"the plan is mission {found!r}, not {mission_id!r}")


def export_qgc_plan(graph: Graph, mission_id: str, codename: str) -> tuple[str, list[str]]:
    """A QGroundControl ``.plan`` (JSON text) of vehicle ``codename``'s plan in mission ``mission_id``
    (``graph`` holds that mission's plan, and its fleet when known), and notes."""
    _one_mission(graph, mission_id)
    return export_qgc(vehicle_plan(graph, codename))


def export_neptus_mission(
    graph: Graph, mission_id: str, neptus_ids: Mapping[str, str] | None = None
) -> tuple[bytes, list[str]]:
    """A Neptus ``.nmisz`` (bytes) with one plan per vehicle of mission ``mission_id``, and notes."""
    _one_mission(graph, mission_id)
    plans = [vehicle_plan(graph, codename) for codename in sorted(vehicle_codenames(graph))]
    return export_neptus(plans, neptus_ids)
