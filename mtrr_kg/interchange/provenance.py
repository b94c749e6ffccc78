"""Where an imported plan came from, recorded with PROV-O.

    plan  prov:wasGeneratedBy  import ;  prov:wasDerivedFrom  source .
    import  a mtrr:PlanImport ;  prov:used source ;  prov:endedAtTime T ;
            prov:wasAssociatedWith mtrr:Manager .
    source  a prov:Entity ;  mtrr:fileName "x.plan" ;  mtrr:sha256 "…" ;  prov:wasAttributedTo tool .
    tool  a prov:SoftwareAgent ;  rdfs:label "QGroundControl" .

The source is named by its hash, so two imports of the same bytes name the same entity.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from datetime import UTC, datetime

from rdflib import Graph, Literal, URIRef

from mtrr_kg import vocab as V

__all__ = ["Provenance", "add_provenance", "provenance_of"]


@dataclass(frozen=True)
class Provenance:
    """The source file (name and SHA-256 of its bytes), the tool named in it, and the import time."""

    file_name: str
    sha256: str
    tool: str
    imported_at: datetime


def provenance_of(data: bytes, file_name: str, tool: str, now: datetime | None = None) -> Provenance:
    """The provenance of an import of ``data`` now (or at ``now``, a UTC time)."""
    return Provenance(
        file_name=file_name,
        sha256=hashlib.sha256(data).hexdigest(),
        tool=tool,
        imported_at=(now or datetime.now(UTC)).astimezone(UTC),
    )


def add_provenance(graph: Graph, plan: URIRef, prov: Provenance) -> None:
    """Add the PROV description of ``prov`` for ``plan`` to ``graph``."""
    source = V.data_iri("source", prov.sha256)
    activity = V.data_iri("import", prov.sha256, prov.imported_at.strftime("%Y%m%dT%H%M%S.%fZ"))
    tool = V.data_iri("tool", prov.tool)
    graph.add((plan, V.PROV.wasGeneratedBy, activity))
    graph.add((plan, V.PROV.wasDerivedFrom, source))
    graph.add((activity, V.RDF.type, V.PlanImport))
    graph.add((activity, V.PROV.used, source))
    graph.add((activity, V.PROV.wasAssociatedWith, V.ManagerAgent))
    graph.add(
        (
            activity,
            V.PROV.endedAtTime,
            Literal(prov.imported_at.strftime("%Y-%m-%dT%H:%M:%S.%fZ"), datatype=V.XSD.dateTime),
        )
    )
    graph.add((source, V.RDF.type, V.PROV.Entity))
    graph.add((source, V.fileName, Literal(prov.file_name)))
    graph.add((source, V.sha256, Literal(prov.sha256)))
    graph.add((source, V.PROV.wasAttributedTo, tool))
    graph.add((tool, V.RDF.type, V.PROV.SoftwareAgent))
    graph.add((tool, V.RDFS.label, Literal(prov.tool)))
