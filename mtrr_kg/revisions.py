"""Walking PROV revision chains of a running plan's actions.

A plan change records its history in the plan graph itself (see :mod:`mtrr_kg.adaptation`): an edit
withdraws an action (``prov:wasInvalidatedBy``) and its replacements point back at it
(``new prov:wasRevisionOf old``); a reassignment copies an action to another vehicle
(``copy prov:wasDerivedFrom original``). These functions follow those links; they read the graph
and never change it.
"""

from __future__ import annotations

from rdflib import Graph
from rdflib.term import Node

from mtrr_kg import vocab as V

__all__ = ["MAX_CHAIN", "standing_versions"]

#: How many plan changes deep a chain is followed. A chain this long is malformed (a plan never sees
#: so many changes of one action); it is cut there rather than recursed into forever.
MAX_CHAIN = 64


def standing_versions(graph: Graph, action: Node, *, _depth: int = 0) -> set[Node]:
    """The actions that stand for ``action`` in the plan as it is now.

    * ``action`` withdrawn by an edit (it has a ``prov:wasInvalidatedBy``): the union of the standing
      versions of its revisions (the subjects of ``prov:wasRevisionOf action``) — the empty set when
      the edit skipped it without replacement.
    * otherwise, ``action`` copied by a reassignment (subjects of ``prov:wasDerivedFrom action``
      exist): the union of the standing versions of every copy (the original itself is not included).
    * otherwise ``{action}``.

    A chain longer than :data:`MAX_CHAIN` contributes nothing past that depth. The result is what a
    dependency on ``action`` waits for in a running plan.
    """
    if _depth > MAX_CHAIN:
        return set()
    prov = V.PROV
    if (action, prov.wasInvalidatedBy, None) in graph:
        revisions = graph.subjects(prov.wasRevisionOf, action)
        return {t for r in revisions for t in standing_versions(graph, r, _depth=_depth + 1)}
    copies = list(graph.subjects(prov.wasDerivedFrom, action))
    if copies:
        return {t for c in copies for t in standing_versions(graph, c, _depth=_depth + 1)}
    return {action}
