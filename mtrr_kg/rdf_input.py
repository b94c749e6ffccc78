"""Guards on untrusted RDF input, applied by :func:`mtrr_kg.plan.read_rdf` before and while parsing.

A plan comes from anyone who can write a file or send a start: reading it must not reach the network,
expand entities, read without end or grow memory without bound. Each guard refuses with an
:class:`~mtrr_kg.errors.InputError` (``mtrr validate`` exit 2) naming the source and what is wrong:

* :func:`read_capped` reads at most ``max_bytes + 1`` bytes, whatever the file claims to be (a pipe,
  ``/dev/stdin`` or a growing file report no size, or a wrong one);
* :func:`check_json_ld` refuses a remote ``@context`` (or ``@import``): rdflib would fetch it, so an
  untrusted plan could make the station request any URL, and hang on a server that never answers;
* :func:`check_xml` refuses DTD entity declarations (``<!ENTITY``): nested entities expand a few
  hundred bytes into gigabytes ("billion laughs"), and external ones name files or URLs to read;
* :func:`check_turtle_lists` refuses a Turtle collection ``( … )`` longer than ``max_list_items``
  before parsing: rdflib's Turtle parser reads a whole collection before it makes a triple of it, so
  the triple cap comes too late (a 5.3 MB list took 25 s to reach it);
* :class:`CappedMemory` is the parser's store: it refuses the triple past ``max_triples``, so the
  parser stops there and memory stays proportional to the limit.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from rdflib.graph import _ContextType, _TripleType
from rdflib.plugins.stores.memory import Memory

from mtrr_kg.errors import InputError

__all__ = [
    "CappedMemory",
    "TooManyTriples",
    "check_json_ld",
    "check_turtle_lists",
    "check_xml",
    "read_capped",
]

#: rdflib format names parsed by the RDF/XML parser (expat, which expands internal entities).
XML_FORMATS = frozenset({"xml", "pretty-xml", "application/rdf+xml", "trix"})
#: rdflib format names parsed by the JSON-LD parser (which fetches remote contexts).
JSON_LD_FORMATS = frozenset({"json-ld", "application/ld+json"})

#: rdflib format names parsed by the Turtle family's parser (collections written ``( … )``).
TURTLE_FORMATS = frozenset({"turtle", "ttl", "n3", "trig", "text/turtle"})

_CHUNK = 1 << 20

# Turtle tokens, enough to find collections: strings (with a datatype or language), IRIs and
# comments are single tokens, so a parenthesis inside them is not structure.
_TURTLE_TOKEN = re.compile(
    r"""
      (?P<comment>\#[^\n]*)
    | (?P<string>(?:'{3}(?:[^'\\]|\\.|'(?!''))*'{3}|"{3}(?:[^"\\]|\\.|"(?!""))*"{3}
                 |'(?:[^'\\\n]|\\.)*'|"(?:[^"\\\n]|\\.)*")
                 (?:\^\^(?:<[^>\s]*>|[^\s()\[\];,]+)|@[A-Za-z][A-Za-z0-9-]*)?)
    | (?P<iri><[^>\s]*>)
    | (?P<open>\()
    | (?P<close>\))
    | (?P<bopen>\[)
    | (?P<bclose>\])
    | (?P<word>[^\s()\[\]\#"'<;,]+)
    """,
    re.VERBOSE,
)


class TooManyTriples(Exception):
    """Raised by :class:`CappedMemory` from inside a parser; read_rdf turns it into an InputError."""


def read_capped(path: Path, max_bytes: int | None) -> bytes:
    """The bytes of ``path``, but never more than ``max_bytes + 1`` of them: a result longer than
    ``max_bytes`` means the input is too large (the caller says so). The size is counted while
    reading, never taken from ``stat``. OSError is left to the caller."""
    chunks: list[bytes] = []
    total = 0
    with path.open("rb") as stream:
        while max_bytes is None or total <= max_bytes:
            want = _CHUNK if max_bytes is None else min(_CHUNK, max_bytes + 1 - total)
            chunk = stream.read(want)
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
    return b"".join(chunks)


def check_json_ld(text: str, label: str, *, allow_remote_context: bool = False) -> None:
    """Refuse JSON-LD whose contexts are fetched from elsewhere (unless ``allow_remote_context``).

    Looks at every ``@context`` at any depth (a string, a list of them, or an ``@import`` inside a
    context object). Text that is not JSON is left to the parser, which reports the syntax error.
    """
    if allow_remote_context:
        return
    try:
        data = json.loads(text)
    except RecursionError:
        raise InputError(f"{label}: JSON nested too deeply to be a plan") from None
    except ValueError:
        return
    for remote in _remote_contexts(data):
        raise InputError(
            f"{label}: JSON-LD remote context {remote!r} refused: reading a plan never fetches from "
            "the network",
            hint="put the context inline, or pass --allow-remote-context if you trust this file",
        )


def _remote_contexts(data: Any) -> Iterator[str]:
    # Iterative, so that depth costs no recursion; json.loads already bounded the depth.
    stack = [data]
    while stack:
        item = stack.pop()
        if isinstance(item, list):
            stack.extend(item)
        elif isinstance(item, dict):
            for key, value in item.items():
                if key == "@context":
                    yield from _context_references(value)
                if isinstance(value, (dict, list)):
                    stack.append(value)


def _context_references(context: Any) -> Iterator[str]:
    for entry in context if isinstance(context, list) else [context]:
        if isinstance(entry, str):
            yield entry
        elif isinstance(entry, dict) and isinstance(entry.get("@import"), str):
            yield entry["@import"]


def check_xml(text: str, label: str) -> None:
    """Refuse RDF/XML that declares entities (``<!ENTITY``), internal or external."""
    at = text.find("<!ENTITY")
    if at >= 0:
        line = text.count("\n", 0, at) + 1
        raise InputError(
            f"{label}, line {line}: RDF/XML entity declarations are refused (entity expansion can "
            "turn a small file into gigabytes, and external entities read other files or URLs)",
            hint="write the IRIs out in full, or convert the file to Turtle",
        )


def check_turtle_lists(text: str, max_items: int) -> int | None:
    """The size of the first Turtle collection longer than ``max_items`` (None if there is none).

    A lexical scan (linear, stopping at the first long collection): a blank node ``[ … ]`` in a
    collection is one item; text that is not Turtle is left to the parser.
    """
    if "(" not in text:
        return None
    stack: list[int] = []  # items so far in each open collection; -1 for an open blank node
    for match in _TURTLE_TOKEN.finditer(text):
        kind = match.lastgroup
        if kind == "comment":
            continue
        if kind in ("open", "bopen"):
            if stack and stack[-1] >= 0:
                stack[-1] += 1
            stack.append(0 if kind == "open" else -1)
        elif kind in ("close", "bclose"):
            if stack:
                stack.pop()
        elif stack and stack[-1] >= 0:
            stack[-1] += 1
            if stack[-1] > max_items:
                return stack[-1]
    return None


class CappedMemory(Memory):
    """rdflib's in-memory store, refusing to hold more than ``max_triples`` (None: no cap).

    The cap counts triples as the parser adds them (a repeated triple is counted again; the parser
    produces few). Set ``max_triples`` to None after parsing so the graph can be used freely.
    """

    def __init__(self, max_triples: int | None) -> None:
        super().__init__()
        self.max_triples = max_triples
        self._added = 0

    def add(self, triple: _TripleType, context: _ContextType, quoted: bool = False) -> None:
        if self.max_triples is not None:
            self._added += 1
            if self._added > self.max_triples:
                raise TooManyTriples
        super().add(triple, context, quoted)
