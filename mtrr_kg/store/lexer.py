"""A small SPARQL lexer: just enough to find keywords, variables and braces outside strings, IRIs and
comments. What it is for: the parameter binder (:mod:`mtrr_kg.store.binding`), which must place terms
at exact offsets of a text, and the guards that look for a keyword (``SERVICE``, ``LOAD``) so that one
inside a literal or a comment does not count. What a text *is* (its form, its projection) is told by
a real parser, in :mod:`mtrr_kg.store.forms`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable

__all__ = ["UPDATE_KEYWORDS", "keywords", "tokens"]

_TOKEN_RE = re.compile(
    r"""
      (?P<comment>\#[^\n]*)
    | (?P<string>'''(?:[^'\\]|\\.|'(?!''))*'''|\"\"\"(?:[^"\\]|\\.|"(?!""))*\"\"\"
                 |'(?:[^'\\\n]|\\.)*'|"(?:[^"\\\n]|\\.)*")
    | (?P<iri><[^\x00-\x20<>"{}|^`\\]*>)
    | (?P<var>[?$][A-Za-z0-9_]+)
    | (?P<word>[A-Za-z_][A-Za-z0-9_\-.]*(?::[^\s{}()\[\];,]*)?|:[^\s{}()\[\];,]*)
    | (?P<open>\{)
    | (?P<close>\})
    | (?P<semi>;)
    | (?P<lparen>\()
    | (?P<rparen>\))
    | (?P<space>\s+)
    | (?P<other>.)
    """,
    re.VERBOSE | re.DOTALL,
)

UPDATE_KEYWORDS = frozenset(
    {"INSERT", "DELETE", "LOAD", "CLEAR", "DROP", "CREATE", "ADD", "MOVE", "COPY", "WITH"}
)


def tokens(text: str) -> Iterable[tuple[str, str, int]]:
    """(kind, value, offset) for each significant token; comments and whitespace dropped."""
    for match in _TOKEN_RE.finditer(text):
        kind = match.lastgroup or "other"
        if kind not in ("comment", "space"):
            yield kind, match.group(), match.start()


def keywords(text: str) -> Iterable[str]:
    """The bare words of a SPARQL text, upper-cased, outside strings, IRIs and comments (``SERVICE``,
    ``LOAD``…): what a guard looks at, so a keyword inside a literal or a comment does not count."""
    for kind, value, _ in tokens(text):
        if kind == "word" and ":" not in value:
            yield value.upper()
