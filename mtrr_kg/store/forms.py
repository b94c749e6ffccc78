"""What a SPARQL text is — its form, its projection, whether it federates — told by rdflib's parser.

The guards of the read path (:meth:`GraphStore.select` refusing an update, ``run_query`` refusing a
``SERVICE``) and the table columns of ``mtrr query`` ask these. A parser, not a lexer: the form is the
grammar's production, so no comment, string literal, prologue trick or operation smuggled after a
``;`` changes the answer. Nothing is evaluated: texts are parsed only (never run on a scratch store,
which would make a ``SERVICE`` or a ``LOAD`` reach the network).

rdflib's parser is pure Python (about 20 ms for a typical named query), so each answer is cached by
text; the embedded store does not ask on its hot path at all (pyoxigraph's own parser refuses an
update sent to the query path, :mod:`mtrr_kg.store.oxigraph`).
"""

from __future__ import annotations

from collections.abc import Iterator
from functools import lru_cache
from typing import TYPE_CHECKING, Any

from mtrr_kg.store.lexer import keywords

if TYPE_CHECKING:
    from rdflib.plugins.sparql.parserutils import CompValue

__all__ = ["QUERY_FORMS", "projected_variables", "query_form", "syntax_error", "uses_service"]

#: The grammar's query productions → the form's keyword.
_FORMS = {
    "SelectQuery": "SELECT",
    "AskQuery": "ASK",
    "ConstructQuery": "CONSTRUCT",
    "DescribeQuery": "DESCRIBE",
}
QUERY_FORMS = frozenset(_FORMS.values())


@lru_cache(maxsize=2048)
def _parsed(text: str) -> tuple[str, Any, str | None]:
    """(form, parse tree or None, syntax error or None): ``UPDATE`` for anything that is no query."""
    # Imported on first use: pyparsing and rdflib's grammar take a tenth of a second to load, which a
    # command that parses no SPARQL should not pay.
    from pyparsing.exceptions import ParseBaseException
    from rdflib.plugins.sparql.parser import parseQuery, parseUpdate

    # What parsing hostile text may raise besides a syntax error: deep nesting exhausts the recursion.
    parse_errors = (ParseBaseException, RecursionError, ValueError, TypeError)
    try:
        tree = parseQuery(text)
        return _FORMS[tree[1].name], tree, None
    except parse_errors as exc:
        error = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    try:
        return "UPDATE", parseUpdate(text), None
    except parse_errors:
        return "UPDATE", None, error


def query_form(text: str) -> str:
    """The form of a SPARQL text: ``SELECT``, ``ASK``, ``CONSTRUCT``, ``DESCRIBE`` or ``UPDATE``.

    A text is a query only if it parses as one; anything else (an update, a query with an update
    after it, text that does not parse) is ``UPDATE``, so it is never taken for a read."""
    return _parsed(text)[0]


def syntax_error(text: str) -> str | None:
    """The parser's message (with its line and column) for a text that is neither a query nor an
    update; None for one that parses."""
    return _parsed(text)[2]


def projected_variables(text: str) -> tuple[str, ...] | None:
    """The variables a SELECT projects, in order (``?x`` and ``(… AS ?y)``); None for ``SELECT *``
    or another form."""
    form, tree, _ = _parsed(text)
    if form != "SELECT":
        return None
    projection = dict(tree[1]).get("projection")  # CompValue.get answers a missing key with its name
    if not projection:  # SELECT *
        return None
    names = []
    for item in projection:
        fields = dict(item)
        names.append(str(fields["evar"] if "evar" in fields else fields["var"]))
    return tuple(names)


def _nodes(value: object) -> Iterator[CompValue]:
    from pyparsing import ParseResults
    from rdflib.plugins.sparql.parserutils import CompValue

    stack = [value]
    while stack:
        node = stack.pop()
        if isinstance(node, CompValue):
            yield node
            stack.extend(dict(node).values())
        elif isinstance(node, (list, tuple, ParseResults)):
            stack.extend(node)


def uses_service(text: str) -> bool:
    """True when a SPARQL text has a ``SERVICE`` clause (a federated query: the engine would send a
    request to the named endpoint), in a query or an update. A text the parser does not accept
    counts when the word ``SERVICE`` appears in it outside strings and comments (an engine may accept
    what this parser does not: the guard errs on the side of refusing)."""
    _, tree, _ = _parsed(text)
    if tree is None:
        return "SERVICE" in keywords(text)
    return any(node.name == "ServiceGraphPattern" for node in _nodes(tree))
