"""Parameters as a person writes them: a vehicle, mission or action named the way people name it.

A named query declares a parameter's *kind* in its header (``# param: vehicle vehicle The vehicle``,
see docs/queries.md); a value of such a parameter may be

- a full IRI (``https://example.org/trondheim/fleet/NTNU``) or a prefixed one (``data:…``), taken as is;
- a **vehicle** codename (``NTNU``) or the local name of a vehicle IRI;
- a **mission** id (``fig4``) or the local name of a mission IRI;
- an **action**'s local name (``porto1-h2``), or ``MISSION/LOCAL`` (``fig4/porto1-h2``) when several
  stored missions have an action of that name.

Names are looked up in the store (the fleet graph and the mission graphs) by the ``resolve/*`` queries:
an exact match wins over a match that differs only in case. A name that matches nothing, or more than
one IRI, is a :class:`~mtrr_kg.errors.QueryError` naming the parameter and the candidates. ``mtrr query
--param`` and the endpoint's ``/queries/{name}?param=value`` both resolve through :func:`resolve_values`.
"""

from __future__ import annotations

import difflib
from collections import defaultdict
from collections.abc import Mapping
from urllib.parse import unquote

from rdflib import URIRef

from mtrr_kg.errors import UnknownTerm
from mtrr_kg.named_queries import is_written_iri, load_query
from mtrr_kg.store.base import GraphStore

__all__ = ["NAMED_KINDS", "is_written_iri", "resolve_name", "resolve_values"]

#: Parameter kinds whose values may be names, and the query listing the names of each.
NAMED_KINDS = {"vehicle": "resolve/vehicles", "mission": "resolve/missions", "action": "resolve/actions"}


def _local(iri: str) -> str:
    return unquote(iri.rstrip("/").rsplit("/", 1)[-1].rsplit("#", 1)[-1])


def _names(store: GraphStore, kind: str) -> dict[str, set[str]]:
    """name → IRIs it can refer to, for every ``kind`` the store holds."""
    names: dict[str, set[str]] = defaultdict(set)
    # The name lists take no parameters: run on the store directly (mtrr_kg.queries, which binds
    # and resolves parameters, calls this module, never the other way round).
    for row in store.select(load_query(NAMED_KINDS[kind]).text):
        item = row.get("item")
        if not isinstance(item, URIRef):
            continue
        iri = str(item)
        label = str(row["label"]) if "label" in row else None
        local = _local(iri)
        names[local].add(iri)
        if kind == "action":
            if label is not None:
                names[f"{label}/{local}"].add(iri)
        elif label is not None:
            names[label].add(iri)
    return names


def resolve_name(store: GraphStore, kind: str, value: str, param: str | None = None) -> URIRef:
    """The IRI of the ``kind`` (vehicle, mission, action) a person called ``value``.

    Raises QueryError naming the parameter (``param``) and the candidates when ``value`` names
    nothing, or more than one IRI."""
    what = f"parameter {param!r} ({kind})" if param else kind
    names = _names(store, kind)
    found = names.get(value)
    if not found:
        folded = value.casefold()
        found = set().union(*(iris for name, iris in names.items() if name.casefold() == folded))
    if len(found) == 1:
        return URIRef(next(iter(found)))
    if found:
        raise UnknownTerm(
            f"{what}: {value!r} is ambiguous, it names {len(found)}: {', '.join(sorted(found))}",
            hint="give the full IRI"
            + (", or MISSION/NAME (e.g. " + _qualified(names, found) + ")" if kind == "action" else ""),
        )
    known = sorted(names)
    close = difflib.get_close_matches(value, known, n=5, cutoff=0.5)
    if close:
        hint = f"did you mean {', '.join(close)}?"
    elif known:
        shown = ", ".join(known[:12]) + (f" and {len(known) - 12} more" if len(known) > 12 else "")
        hint = f"known: {shown}"
    else:
        hint = f"the store holds no {kind} yet"
    raise UnknownTerm(f"{what}: no {kind} named {value!r} in {store.url}", hint=hint)


def _qualified(names: Mapping[str, set[str]], iris: set[str]) -> str:
    examples = sorted(name for name, found in names.items() if "/" in name and found & iris)
    return ", ".join(examples[:3]) or "fig4/porto1-h2"


def resolve_values(
    store: GraphStore, kinds: Mapping[str, str], values: Mapping[str, object]
) -> dict[str, object]:
    """``values`` with every name given to a parameter of a named kind replaced by its IRI.

    ``kinds`` maps parameter names to their declared types; values of other parameters, and values
    already written as IRIs, pass through unchanged (the declared type converts them later)."""
    out = dict(values)
    for name, value in values.items():
        kind = kinds.get(name)
        if kind in NAMED_KINDS and isinstance(value, str) and not isinstance(value, URIRef):
            text = value.strip()
            if text and not is_written_iri(text):
                out[name] = resolve_name(store, kind, text, name)
    return out
