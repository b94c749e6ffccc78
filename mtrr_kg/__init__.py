"""mtrr-kg: a knowledge-graph-first mission manager for cooperative autonomous vehicles.

The OWL ontology (``ontology/mtrr.ttl``) is the primary model; plans are validated with SHACL,
stored in a graph store, and dispatched task by task to vehicles; reports flow back into the graph
and into a relational history. See ``docs/architecture.md``.
"""

__version__ = "0.1.0"
