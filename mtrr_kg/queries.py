"""Running named SPARQL queries (:mod:`mtrr_kg.named_queries` loads and checks them): names resolved,
parameters bound safely, updates and federated queries refused unless allowed.

Values given as Python objects or strings are converted to RDF terms by declared type and handed to
the store as bindings: they are never formatted into the query text. Parameters of the named kinds
(``vehicle``, ``mission``, ``action``) may be given as a codename, mission id or local name, resolved
against the store first (:mod:`mtrr_kg.resolve`).

Queries are read-only unless explicitly allowed: :func:`run_select` and :func:`run_query` refuse a
text whose form is an update (found by parsing the text, so a comment or a string literal cannot fool
it), :func:`run_update` runs only texts declared ``# kind: update``.
"""

from __future__ import annotations

from rdflib import Graph
from rdflib.term import Node

from mtrr_kg.errors import QueryError
from mtrr_kg.named_queries import (
    PARAM_TYPES,
    PREFIXES,
    NamedQuery,
    Param,
    is_written_iri,
    list_queries,
    load_query,
    parse_query,
)
from mtrr_kg.resolve import NAMED_KINDS, resolve_values
from mtrr_kg.store.base import GraphStore, Row
from mtrr_kg.store.terms import uses_service

__all__ = [
    "PARAM_TYPES",
    "PREFIXES",
    "NamedQuery",
    "Param",
    "is_written_iri",
    "list_queries",
    "load_query",
    "parse_query",
    "resolve_params",
    "run_query",
    "run_select",
    "run_update",
]


def _resolve(name_or_query: str | NamedQuery) -> NamedQuery:
    return name_or_query if isinstance(name_or_query, NamedQuery) else load_query(name_or_query)


def resolve_params(store: GraphStore, query: NamedQuery, params: dict[str, object]) -> dict[str, Node]:
    """Bind ``params`` for ``query`` on ``store``: names given to vehicle, mission and action parameters
    are resolved to IRIs first (:func:`mtrr_kg.resolve.resolve_values`), then every value is converted
    by its declared type (:meth:`NamedQuery.bind`). Raises QueryError naming the parameter."""
    kinds = {p.name: p.type for p in query.params}
    if any(kinds.get(name) in NAMED_KINDS for name in params):
        for name in params:
            query.param(name)  # an unknown parameter is named before any lookup
        params = resolve_values(store, kinds, params)
    return query.bind(**params)


# --- running
def run_select(store: GraphStore, name_or_query: str | NamedQuery, /, **params: object) -> list[Row]:
    """Run a named SELECT with ``params`` bound; rows map variable names to rdflib terms."""
    query = _resolve(name_or_query)
    if query.form != "SELECT":
        raise QueryError(f"query {query.name!r} is {_article(query.form)}, not a SELECT")
    return store.select(query.text, resolve_params(store, query, params))


def run_update(store: GraphStore, name_or_query: str | NamedQuery, /, **params: object) -> None:
    """Run a named update (declared ``# kind: update``) with ``params`` bound."""
    query = _resolve(name_or_query)
    if not query.is_update:
        raise QueryError(f"query {query.name!r} is not an update (its header has no '# kind: update')")
    store.update(query.text, resolve_params(store, query, params))


def run_query(
    store: GraphStore,
    name_or_query: str | NamedQuery,
    /,
    *,
    allow_update: bool = False,
    allow_service: bool = False,
    **params: object,
) -> list[Row] | bool | Graph | None:
    """Run any named query by its form: rows for SELECT, a bool for ASK, a graph for CONSTRUCT or
    DESCRIBE. An update runs only with ``allow_update=True`` (returns None); otherwise QueryError.

    A text with a ``SERVICE`` clause runs only with ``allow_service=True``: otherwise it is a
    QueryError before anything runs, because the engine would send requests from the station to
    whatever endpoint the text names (issue 14, item 15)."""
    query = _resolve(name_or_query)
    if not allow_service and uses_service(query.text):
        raise QueryError(
            f"query {query.name!r} has a SERVICE clause: it would send requests from this station "
            "to another SPARQL endpoint, which is refused here (pass --allow-service to allow it)"
        )
    bindings = resolve_params(store, query, params)
    form = query.form
    if form == "UPDATE":
        if not allow_update:
            raise QueryError(
                f"query {query.name!r} is an update and the store is read-only here",
                hint="pass --allow-update to run it",
            )
        store.update(query.text, bindings)
        return None
    if form == "SELECT":
        return store.select(query.text, bindings)
    if form == "ASK":
        return store.ask(query.text, bindings)
    return store.construct(query.text, bindings)


def _article(form: str) -> str:
    return "an update" if form == "UPDATE" else f"{'an' if form[0] in 'AEIOU' else 'a'} {form}"
