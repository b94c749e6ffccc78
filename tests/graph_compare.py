"""Graph content after crashes (issue 14, item 18): the crashed run's graph against the graph a
crash-free writer makes from the same accepted reports, compared quad by quad modulo times.

The reference is built from a copy of the crashed run's history (the journal of record: what was
accepted), on a fresh embedded graph, by one :class:`~mtrr_kg.store.writer.GraphWriter` that knows the
fleet's vehicle IRIs from the start and writes the whole journal in one go: no crash, no restart, no
replay. What a start stores itself (the plan and the vehicle descriptions: each mission's
``plan_text`` in history) is left out on both sides, and so are the two graphs written beside the
journal: the ontology (loaded from its files when a station opens) and the audit of operator commands;
everything the journal produced must be equal.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pyoxigraph as ox

from mtrr_kg.plan import parse_fleet, read_rdf
from mtrr_kg.store.graph import open_graph_store
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter

_DATETIME = "http://www.w3.org/2001/XMLSchema#dateTime"
#: Named graphs not written by the journal (mtrr_kg/ontology_graph.py, mtrr_kg/audit.py).
BESIDE_THE_JOURNAL = {"<https://w3id.org/mtrr/graph/ontology>", "<https://w3id.org/mtrr/graph/operators>"}


def _term(term: object) -> str:
    if isinstance(term, ox.Literal) and term.datatype.value == _DATETIME:
        return '"T"^^xsd:dateTime'  # modulo times: manager and vehicle times alike
    return str(term)


def normalized_quads(nquads: bytes, leave_out: set[str]) -> set[str]:
    """Each quad as text, xsd:dateTime literals replaced by one placeholder, minus the quads whose
    triple is in ``leave_out``."""
    out: set[str] = set()
    for quad in ox.parse(nquads, format=ox.RdfFormat.N_QUADS):
        triple = f"{quad.subject} {quad.predicate} {quad.object}"
        if triple not in leave_out and str(quad.graph_name) not in BESIDE_THE_JOURNAL:
            out.add(f"{_term(quad.subject)} {quad.predicate} {_term(quad.object)} {quad.graph_name}")
    return out


def compare_with_crash_free(
    sqlite: Path, graph_dir: Path, fleet: Path, work: Path
) -> tuple[set[str], set[str]]:
    """(missing, extra): journal quads the crashed graph lacks, and quads it has that a crash-free
    writer would not have written. Both empty when the crashes left no trace in the graph."""
    work.mkdir(parents=True, exist_ok=True)
    copy = work / "history.sqlite"
    shutil.copy(sqlite, copy)
    iris = {v.codename: iri for iri, v in parse_fleet(read_rdf(fleet)).items()}
    with History(f"sqlite:///{copy}") as history:
        # Through a store, so that literals take the canonical forms the graph gives them ("12.0"
        # is stored as "12").
        plan = ox.Store()
        for mission in history.missions():
            plan.load(mission.plan_text.encode(), format=ox.RdfFormat.N_TRIPLES)
        started = {f"{q.subject} {q.predicate} {q.object}" for q in plan}
        history.set_watermark("graph", 0)
        reference = open_graph_store(f"oxigraph:{work / 'graph'}")
        try:
            GraphWriter(history, reference, vehicle_iris=iris, replay=False).flush()
            expected = normalized_quads(reference.export("nquads"), started)
        finally:
            reference.close()
    crashed = open_graph_store(f"oxigraph:{graph_dir}")
    try:
        got = normalized_quads(crashed.export("nquads"), started)
    finally:
        crashed.close()
    return expected - got, got - expected
