"""The ontology as a named graph of the store (``vocab.ONTOLOGY_GRAPH``), for queries to read.

The manager decides from the ontology in memory; analysts' queries (``queries/competency/*``) find task
types, their requirements and the class hierarchy in this graph instead, on the store of a running
manager: ``GRAPH graph:ontology { mtrr:SURVEY mtrr:requiresCapability ?c }``. Every station loads it
at start (:func:`ensure_ontology_graph`); it is reloaded only when the shipped files changed.
"""

from __future__ import annotations

import hashlib
import logging

from rdflib import Literal, URIRef
from rdflib.namespace import OWL

from mtrr_kg import vocab
from mtrr_kg.resources import ontology_dir
from mtrr_kg.store.base import GraphStore

__all__ = ["ONTOLOGY_FILES", "ensure_ontology_graph", "ontology_digest"]

log = logging.getLogger(__name__)

#: The files that make up the ontology graph: the model and its alignments.
ONTOLOGY_FILES = ("mtrr.ttl", "imports.ttl")


def ontology_digest() -> str:
    """A digest of the shipped ontology files (changes whenever one of them does)."""
    digest = hashlib.sha256()
    for name in ONTOLOGY_FILES:
        digest.update((ontology_dir() / name).read_bytes())
    return f"mtrr-kg ontology sha256:{digest.hexdigest()}"


def ensure_ontology_graph(store: GraphStore) -> bool:
    """Load the ontology into ``vocab.ONTOLOGY_GRAPH`` unless the store holds these very files already.

    The digest triple is written last, so a load cut short (a crash) is redone at the next start.
    Returns True when the graph was (re)loaded. Raises the store's errors (StoreError)."""
    from mtrr_kg.queries import run_select

    wanted = ontology_digest()
    graph = vocab.ONTOLOGY_GRAPH
    rows = run_select(store, "store/ontology-digest", ontologyGraph=graph)
    if [str(row.get("digest")) for row in rows] == [wanted]:
        return False
    store.clear(graph)
    for name in ONTOLOGY_FILES:
        store.load((ontology_dir() / name).read_bytes(), "turtle", graph)
    store.add([(URIRef(graph), OWL.versionInfo, Literal(wanted), URIRef(graph))])
    store.flush()
    log.info("ontology graph %s loaded (%d quads)", graph, store.count(graph))
    return True
