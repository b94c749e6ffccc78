"""The SPARQL parameter binder: bound values go into a query or update as checked terms, never as text.

Every back end binds the same way, so a query means the same on every store: the checked, serialized
terms (:func:`mtrr_kg.store.terms.sparql_term`) replace the bound variables inside the top-level
WHERE group (SEP-0007 semantics, as pyoxigraph ``substitutions``), and an inline ``VALUES`` block at
the start of that group binds them for what lies outside it (projection, ORDER BY, templates).
Remote endpoints and updates have no other way to receive parameters; pyoxigraph's ``substitutions``
refuse variables outside the projection and updates. Its injection tests are ``tests/test_injection.py``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

from rdflib import Literal, URIRef
from rdflib.term import Node

from mtrr_kg.errors import QueryError
from mtrr_kg.store.forms import query_form
from mtrr_kg.store.lexer import tokens
from mtrr_kg.store.terms import check_variable, sparql_term

__all__ = ["bind", "bind_into_where", "top_groups", "values_block"]


def bind(
    text: str, bindings: Mapping[str, Node] | None, convert: Callable[[Node], Node] | None = None
) -> str:
    """``text`` with ``bindings`` bound (:func:`bind_into_where`), each value first passed through
    ``convert`` when given (a back end's own spelling of a literal). QueryError for a bad name or a
    value that is not an IRI or a literal (a blank node would be a fresh variable)."""
    if not bindings:
        return text
    checked: dict[str, Node] = {}
    for name, term in bindings.items():
        check_variable(name)
        if not isinstance(term, (URIRef, Literal)):
            raise QueryError(f"parameter {name!r}: only IRIs and literals can be bound, not {term!r}")
        checked[name] = convert(term) if convert is not None else term
    return bind_into_where(text, checked)


def values_block(bindings: Mapping[str, Node]) -> str:
    """An inline ``VALUES (?a ?b) { (t1 t2) }`` block for ``bindings``, every term checked."""
    names = [check_variable(name) for name in bindings]
    terms = [sparql_term(bindings[name]) for name in bindings]
    return "VALUES (" + " ".join(f"?{n}" for n in names) + ") { (" + " ".join(terms) + ") }"


def top_groups(text: str) -> list[tuple[int, int, str]]:
    """Each top-level ``{ … }`` as (offset of ``{``, offset of its ``}``, the keyword(s) before it)."""
    groups: list[tuple[int, int, str]] = []
    depth = 0
    parens = 0
    opened = 0
    before = ""
    last_words: list[str] = []
    for kind, value, offset in tokens(text):
        if kind == "open":
            if depth == 0:
                opened = offset
                before = " ".join(last_words[-2:])
            depth += 1
        elif kind == "close":
            depth -= 1
            if depth == 0:
                groups.append((opened, offset, before))
                last_words = ["}"]
            depth = max(depth, 0)
        elif depth == 0:
            if kind == "lparen":
                parens += 1
            elif kind == "rparen":
                parens = max(parens - 1, 0)
            last_words.append(value.upper() if kind == "word" else value)
    return groups


def _substitute(body: str, terms: Mapping[str, str]) -> str:
    """Replace each bound ``?var`` inside a group's body by its serialized term (SEP-0007 style).

    Left alone, so the VALUES block binds them instead: a variable right after ``AS``, the argument
    of ``BOUND(…)`` (so ``FILTER(!BOUND(?p) || …)`` expresses an optional parameter), and the
    projection and solution modifiers of a nested sub-SELECT (where a term is not allowed).
    """
    out: list[str] = []
    last = 0
    depth = 0
    in_projection = False
    projection_parens = 0
    select_at: set[int] = set()
    modifiers_at: set[int] = set()
    previous = ""
    after_bound = False
    for kind, value, offset in tokens(body):
        if kind == "word" and value.upper() == "SELECT":
            in_projection = True
            projection_parens = 0
            select_at.add(depth)
        elif kind == "open":
            in_projection = False
            depth += 1
        elif kind == "close":
            select_at.discard(depth)
            modifiers_at.discard(depth)
            depth -= 1
            if depth in select_at:
                modifiers_at.add(depth)
        elif kind == "lparen" and in_projection:
            projection_parens += 1
        elif kind == "rparen" and in_projection:
            projection_parens -= 1
        elif kind == "var" and value[1:] in terms and previous != "AS" and not after_bound:
            projected = in_projection and projection_parens == 0
            if not projected and depth not in modifiers_at:
                out.append(body[last:offset])
                out.append(terms[value[1:]])
                last = offset + len(value)
        after_bound = kind == "lparen" and previous == "BOUND"
        previous = value.upper() if kind == "word" else value
    out.append(body[last:])
    return "".join(out)


def bind_into_where(text: str, bindings: Mapping[str, Node]) -> str:
    """Bind ``bindings`` into a query or update: the checked, serialized terms replace the bound
    variables inside every top-level WHERE group, and an inline VALUES block at the start of that
    group binds them for what lies outside it (projection, ORDER BY, GROUP BY, templates).

    Substituting (SEP-0007 semantics, as pyoxigraph ``substitutions``) rather than only joining a
    VALUES block matters: a VALUES join leaves a bound variable unbound inside OPTIONAL, UNION and
    sub-groups, which changes answers. For a query without the ``WHERE`` keyword the pattern is
    the first top-level group (the second for ``CONSTRUCT { template } { pattern }``). The short forms
    ``DELETE WHERE`` and ``CONSTRUCT WHERE`` get the substitution only; a text with no pattern to bind
    into (``INSERT DATA``) is refused with QueryError.
    """
    if not bindings:
        return text
    block = values_block(bindings)
    terms = {name: sparql_term(term) for name, term in bindings.items()}
    form = query_form(text)
    spans: list[tuple[int, int, bool]] = []  # (open, close, short form)
    for index, (opened, closed, before) in enumerate(top_groups(text)):
        words = before.split()
        keyword = words[-1] if words else ""
        if keyword == "WHERE":
            spans.append((opened, closed, len(words) > 1 and words[-2] in ("DELETE", "CONSTRUCT")))
        elif (form in ("SELECT", "ASK", "DESCRIBE") and index == 0) or (form == "CONSTRUCT" and index == 1):
            spans.append((opened, closed, False))
    if form != "UPDATE":
        spans = spans[:1]
    if not spans:
        raise QueryError(
            "the update has no WHERE clause to bind parameters into (INSERT DATA cannot be bound)"
        )
    parts = []
    last = 0
    for opened, closed, short in spans:
        parts.append(text[last : opened + 1])
        if not short:
            parts.append(f" {block} ")
        parts.append(_substitute(text[opened + 1 : closed], terms))
        last = closed
    parts.append(text[last:])
    return "".join(parts)
