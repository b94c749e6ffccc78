"""The vehicles' current-state pointer: one per vehicle, whatever the graph held and whoever wrote it."""

from __future__ import annotations

from pathlib import Path

import pytest
from rdflib import BNode, Literal, URIRef

from mtrr_kg import vocab
from mtrr_kg.errors import StoreError, StoreUnavailable
from mtrr_kg.store.base import Bindings, GraphStore
from mtrr_kg.store.history import History
from mtrr_kg.store.writer import GraphWriter
from mtrr_kg.testing import ManagerRig
from tests.conftest import EXAMPLES
from tests.test_history import AUV, started, vector
from tests.test_writer import FlakyStore, graph, history, pointers, sv_count

__all__ = ["graph", "history"]  # fixtures used here

FLEET_TTL = (EXAMPLES / "fleet.ttl").read_text()
NTNU = "https://example.org/trondheim/fleet/NTNU"


def sv(n: int) -> str:
    return str(vocab.data_iri("sv", "AUV1", f"sv-{n}"))


class LostReplyStore(FlakyStore):
    """Applies the next pointer move, then reports it failed (a reply lost after the remote store
    applied it: an HTTP timeout or reset)."""

    lose_next = False

    def update(self, update: str, bindings: Bindings | None = None) -> None:
        self.inner.update(update, bindings)
        if self.lose_next and str(vocab.currentState) in update:
            self.lose_next = False
            raise StoreUnavailable("reply lost after the update was applied (test)")


def test_a_move_applied_but_reported_failed_leaves_one_pointer(history: History, graph: GraphStore) -> None:
    started(history)
    store = LostReplyStore(graph)
    w = GraphWriter(history, store)
    history.append_state_vectors([(vector(1), "m1")])
    w.flush()
    history.append_state_vectors([(vector(5), "m1")])
    store.lose_next = True
    with pytest.raises(StoreUnavailable):
        w.flush()
    assert pointers(graph) == {AUV.iri: sv(5)}  # applied, though reported failed
    history.append_state_vectors([(vector(7), "m1")])
    w.flush()  # the retry: vectors 5 and 7
    assert pointers(graph) == {AUV.iri: sv(7)}
    # What the writer remembered of the batch was dropped with the failure: a late report, older
    # than what the graph names, does not move the pointer back.
    history.append_state_vectors([(vector(6), "m1")])
    w.flush()
    assert pointers(graph) == {AUV.iri: sv(7)}


def test_a_late_report_after_a_lost_reply_does_not_move_the_pointer_back(
    history: History, graph: GraphStore
) -> None:
    started(history)
    store = LostReplyStore(graph)
    w = GraphWriter(history, store, batch_size=1)
    history.append_state_vectors([(vector(1), "m1")])
    w.flush()
    history.append_state_vectors([(vector(5), "m1")])
    store.lose_next = True
    with pytest.raises(StoreUnavailable):
        w.pump()
    # Past the failed batch (as a writer that gave up on it would be): only the graph can say where
    # the pointer is now, so what the writer remembered from before the failure must not be used.
    w.watermark += 1
    history.append_state_vectors([(vector(3), "m1")])  # late: the graph names vector 5
    w.flush()
    assert pointers(graph) == {AUV.iri: sv(5)}


def test_a_pointer_another_writer_moved_is_replaced_not_doubled(history: History, graph: GraphStore) -> None:
    started(history)
    w = GraphWriter(history, graph)
    history.append_state_vectors([(vector(1), "m1")])
    w.flush()
    # Another writer (a SPARQL Update through the endpoint) moves the pointer elsewhere.
    graph.update(
        """DELETE { GRAPH ?g { ?v ?p ?old } } INSERT { GRAPH ?g { ?v ?p ?new } }
        WHERE { GRAPH ?g { ?v ?p ?old } }""",
        {"g": vocab.FLEET_GRAPH, "v": URIRef(AUV.iri), "p": vocab.currentState, "new": URIRef(sv(2))},
    )
    history.append_state_vectors([(vector(4), "m1")])
    w.flush()
    assert pointers(graph) == {AUV.iri: sv(4)}


@pytest.mark.parametrize(
    "junk", [BNode(), Literal("somewhere"), URIRef("https://example.org/not-a-vector")], ids=repr
)
def test_a_pointer_of_any_term_is_replaced(history: History, graph: GraphStore, junk: object) -> None:
    started(history)
    graph.add([(URIRef(AUV.iri), vocab.currentState, junk, vocab.FLEET_GRAPH)])  # type: ignore[list-item]
    w = GraphWriter(history, graph, replay=False)  # knows nothing: reads the graph's pointers
    history.append_state_vectors([(vector(1), "m1")])
    w.flush()  # before: ValueError on the blank node, every retry, the journal stalled
    assert pointers(graph) == {AUV.iri: sv(1)}
    assert w.stats.errors == 0 and w.pending == 0


def test_several_pointers_leave_the_latest_when_the_batch_is_older(
    history: History, graph: GraphStore
) -> None:
    started(history)
    history.append_state_vectors([(vector(n), "m1") for n in (7, 9)])
    GraphWriter(history, graph).flush()
    graph.add([(URIRef(AUV.iri), vocab.currentState, BNode(), vocab.FLEET_GRAPH)])
    graph.add([(URIRef(AUV.iri), vocab.currentState, URIRef(sv(7)), vocab.FLEET_GRAPH)])
    history.append_state_vectors([(vector(3), "m1")])  # older than vector 9
    GraphWriter(history, graph, name="graph")  # a fresh writer replays it
    assert pointers(graph) == {AUV.iri: sv(9)}


class BrokenStore(FlakyStore):
    """Raises ValueError from every update: an unexpected error, not a StoreError."""

    def update(self, update: str, bindings: Bindings | None = None) -> None:
        raise ValueError("unexpected (test)")


def test_an_unexpected_error_is_a_store_error_and_close_goes_on(history: History, graph: GraphStore) -> None:
    started(history)
    w = GraphWriter(history, BrokenStore(graph), replay=False)
    history.append_state_vectors([(vector(1), "m1")])
    with pytest.raises(StoreError, match="unexpected"):
        w.pump()
    with pytest.raises(StoreError):
        w.flush()
    assert w.stats.errors == 2 and w.watermark == 0 and AUV.iri not in w._pointers
    w.stop()  # logged, not raised: the entries stay for the next writer
    GraphWriter(history, graph).flush()
    assert pointers(graph) == {AUV.iri: sv(1)} and sv_count(graph) == (1, 1)


def test_a_fleet_file_carrying_a_current_state_neither_stores_it_nor_freezes_the_writer(
    tmp_path: Path,
) -> None:
    fleet = tmp_path / "fleet.ttl"
    fleet.write_text(
        FLEET_TTL + f"\n<{NTNU}> mtrr:currentState [ mtrr:battery 12 ] .\n"
        f"<{NTNU}> mtrr:currentState <https://example.org/sv/old> .\n"
    )
    with ManagerRig.open(tmp_path, fleet=fleet) as rig:
        assert pointers(rig.graph) == {}, "runtime state is not part of a description"
        rig.fleet.state("NTNU")
        rig.manager.writer.flush()
        [(vehicle, vector)] = pointers(rig.graph).items()
        assert vehicle == NTNU and "/sv/NTNU/" in vector
        assert rig.manager.writer.stats.errors == 0
        rig.manager.close()
