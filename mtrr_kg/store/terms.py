"""Terms at the store boundary: rdflib ⇄ pyoxigraph conversion and a checked SPARQL/N-Quads serializer.

Two jobs, both on the hot path, so both are kept cheap (no rdflib parsing, small caches for the few
IRIs that repeat: predicates, datatypes, graphs):

* :func:`to_ox` / :func:`from_ox` convert single terms between rdflib (the interface's model) and
  pyoxigraph (the embedded engine).
* :func:`sparql_term` serializes a term for a SPARQL text or an N-Quads line, *checking* it first:
  an IRI holding a character that IRIs forbid (``<>"{}|^`\\``, control characters, whitespace) or
  that is not absolute is refused with :class:`~mtrr_kg.errors.QueryError`, and a literal's lexical
  form is escaped, so a bound value can never break out of the text it is placed in.

:func:`values_block` and :func:`bind_into_where` are how remote endpoints (and updates, which
pyoxigraph cannot bind) receive bound parameters: an inline ``VALUES`` block joined at the start of
every top-level ``WHERE`` group.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from functools import lru_cache

import pyoxigraph as ox
from rdflib import BNode, Literal, URIRef
from rdflib.namespace import RDF, XSD
from rdflib.term import Node

from mtrr_kg.errors import ConfigError, InputError, QueryError

__all__ = [
    "EXPORT_PREFIXES",
    "FORMAT_NAMES",
    "OxTerm",
    "RdfFormatInfo",
    "bind_into_where",
    "cached_literal",
    "check_iri",
    "check_variable",
    "format_for_path",
    "from_ox",
    "nquads",
    "projected_variables",
    "query_form",
    "rdf_format",
    "sparql_term",
    "to_ox",
    "to_ox_graph",
    "to_ox_quad",
    "values_block",
]

OxTerm = ox.NamedNode | ox.BlankNode | ox.Literal

# IRIREF of SPARQL 1.1 / N-Quads, plus a scheme so the IRI is absolute (a relative IRI would be
# resolved against whatever base the engine has, which is never what a caller binding a value means).
_IRI_RE = re.compile(r'[A-Za-z][A-Za-z0-9+.\-]*:[^\x00-\x20<>"{}|^`\\]*')
_LANG_RE = re.compile(r"[A-Za-z]{1,8}(-[A-Za-z0-9]{1,8})*")
_BNODE_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_\-.]*")
_VAR_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_XSD_STRING = str(XSD.string)
_RDF_LANGSTRING = str(RDF.langString)
_ESCAPES = str.maketrans({"\\": "\\\\", '"': '\\"', "\n": "\\n", "\r": "\\r"})


def check_iri(value: str) -> str:
    """Return ``value`` if it is an absolute IRI that is safe in SPARQL and N-Quads, else raise QueryError."""
    if not _IRI_RE.fullmatch(value):
        raise QueryError(
            f"not a valid absolute IRI: {value!r}",
            hint='IRIs need a scheme (https:, urn:) and cannot hold spaces or any of <>"{}|^`\\',
        )
    return value


@lru_cache(maxsize=4096)
def _named_node(value: str) -> ox.NamedNode:
    try:
        return ox.NamedNode(value)
    except ValueError as exc:
        raise QueryError(f"not a valid IRI: {value!r} ({exc})") from exc


@lru_cache(maxsize=4096)
def _uriref(value: str) -> URIRef:
    return URIRef(value)


def to_ox(term: Node) -> OxTerm:
    """Convert an rdflib term to pyoxigraph; QueryError for anything else (variables, quoted graphs)."""
    if isinstance(term, URIRef):
        return _named_node(str(term))
    if isinstance(term, Literal):
        lexical = str(term)
        if term.language:
            return ox.Literal(lexical, language=term.language)
        if term.datatype is not None and str(term.datatype) != _XSD_STRING:
            return ox.Literal(lexical, datatype=_named_node(str(term.datatype)))
        return ox.Literal(lexical)
    if isinstance(term, BNode):
        return ox.BlankNode(str(term))
    raise QueryError(f"cannot store {term!r}: only IRIs, literals and blank nodes are RDF terms")


def to_ox_graph(graph: Node | None) -> ox.NamedNode | ox.BlankNode | ox.DefaultGraph:
    """A graph name for pyoxigraph: an IRI or blank node, or the default graph for ``None``."""
    if graph is None:
        return ox.DefaultGraph()
    term = to_ox(graph)
    if isinstance(term, ox.Literal):
        raise QueryError(f"a literal cannot name a graph: {graph!r}")
    return term


def to_ox_quad(s: Node, p: Node, o: Node, g: Node | None) -> ox.Quad:
    """One quad for pyoxigraph; QueryError for a literal subject or a non-IRI predicate."""
    subject = to_ox(s)
    predicate = to_ox(p)
    if isinstance(subject, ox.Literal) or not isinstance(predicate, ox.NamedNode):
        raise QueryError(f"invalid quad: ({s!r}, {p!r}, {o!r}, {g!r})")
    return ox.Quad(subject, predicate, to_ox(o), to_ox_graph(g))


@lru_cache(maxsize=65536)
def cached_literal(value: str, datatype: str, language: str | None) -> Literal:
    """An rdflib literal (``datatype`` ignored with a language; xsd:string gives a plain literal), cached."""
    # rdflib's Literal constructor costs ~5 µs (it re-checks the datatype IRI and parses the value);
    # results repeat many values (depths, speeds, headings, codenames), and literals are immutable.
    if language:
        return Literal(value, lang=language)
    if datatype == _XSD_STRING:
        return Literal(value)
    return Literal(value, datatype=_uriref(datatype))


def from_ox(term: object) -> Node:
    """Convert a pyoxigraph term to rdflib. ``xsd:string`` literals come back as plain literals."""
    if isinstance(term, ox.NamedNode):
        return _uriref(term.value)
    if isinstance(term, ox.Literal):
        return cached_literal(term.value, term.datatype.value, term.language)
    if isinstance(term, ox.BlankNode):
        return BNode(term.value)
    raise QueryError(f"unsupported term in a result: {term!r} (RDF-star triples are not supported)")


def sparql_term(term: Node, *, allow_bnode: bool = False) -> str:
    """Serialize ``term`` for SPARQL or N-Quads text after checking it (see the module docstring).

    Blank nodes are refused unless ``allow_bnode`` (they are fine in data, but in a query a blank
    node label is a fresh variable, so binding one would silently match anything).
    """
    if isinstance(term, URIRef):
        return f"<{check_iri(str(term))}>"
    if isinstance(term, Literal):
        quoted = '"' + str(term).translate(_ESCAPES) + '"'
        if term.language:
            if not _LANG_RE.fullmatch(term.language):
                raise QueryError(f"not a valid language tag: {term.language!r}")
            return f"{quoted}@{term.language}"
        if term.datatype is not None and str(term.datatype) not in (_XSD_STRING, _RDF_LANGSTRING):
            return f"{quoted}^^<{check_iri(str(term.datatype))}>"
        return quoted
    if isinstance(term, BNode):
        if not allow_bnode:
            raise QueryError("a blank node cannot be bound as a query parameter; bind an IRI instead")
        if not _BNODE_RE.fullmatch(str(term)):
            raise QueryError(f"not a valid blank node label: {str(term)!r}")
        return f"_:{term}"
    raise QueryError(f"cannot serialize {term!r}: not an IRI, literal or blank node")


def nquads(quads: Iterable[tuple[Node, Node, Node, Node | None]]) -> str:
    """N-Quads text for ``quads`` (graph ``None`` → default graph), every term checked."""
    lines = []
    for s, p, o, g in quads:
        subject = sparql_term(s, allow_bnode=True)
        predicate = sparql_term(p)
        obj = sparql_term(o, allow_bnode=True)
        if g is None:
            lines.append(f"{subject} {predicate} {obj} .\n")
        else:
            lines.append(f"{subject} {predicate} {obj} {sparql_term(g)} .\n")
    return "".join(lines)


def check_variable(name: str) -> str:
    """Return ``name`` if it is a valid SPARQL variable name (without ``?``), else raise QueryError."""
    if not _VAR_RE.fullmatch(name):
        raise QueryError(f"not a valid parameter name: {name!r} (letters, digits and _ only)")
    return name


def values_block(bindings: Mapping[str, Node]) -> str:
    """An inline ``VALUES (?a ?b) { (t1 t2) }`` block for ``bindings``, every term checked."""
    names = [check_variable(name) for name in bindings]
    terms = [sparql_term(bindings[name]) for name in bindings]
    return "VALUES (" + " ".join(f"?{n}" for n in names) + ") { (" + " ".join(terms) + ") }"


# --- A small SPARQL lexer: just enough to find keywords and braces outside strings, IRIs and comments.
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

QUERY_FORMS = frozenset({"SELECT", "ASK", "CONSTRUCT", "DESCRIBE"})
UPDATE_KEYWORDS = frozenset(
    {"INSERT", "DELETE", "LOAD", "CLEAR", "DROP", "CREATE", "ADD", "MOVE", "COPY", "WITH"}
)


def _tokens(text: str) -> Iterable[tuple[str, str, int]]:
    """(kind, value, offset) for each significant token; comments and whitespace dropped."""
    for match in _TOKEN_RE.finditer(text):
        kind = match.lastgroup or "other"
        if kind not in ("comment", "space"):
            yield kind, match.group(), match.start()


def keywords(text: str) -> Iterable[str]:
    """The bare words of a SPARQL text, upper-cased, outside strings, IRIs and comments (``SERVICE``,
    ``LOAD``…): what a guard looks at, so a keyword inside a literal or a comment does not count."""
    for kind, value, _ in _tokens(text):
        if kind == "word" and ":" not in value:
            yield value.upper()


def query_form(text: str) -> str:
    """The form of a SPARQL text: ``SELECT``, ``ASK``, ``CONSTRUCT``, ``DESCRIBE`` or ``UPDATE``.

    A text is a query only if its first keyword after the prologue is a query form and no update
    keyword or operation separator (``;``) appears outside braces; anything else is ``UPDATE``, so
    a text that smuggles an update after a query is never taken for a read.
    """
    form = None
    for kind, value, _ in _top_level(text):
        word = value.upper() if kind == "word" else None
        if kind == "semi" or word in UPDATE_KEYWORDS:
            return "UPDATE"
        if form is None and word in QUERY_FORMS:
            form = word
        elif form is None and word not in ("BASE", "PREFIX") and kind == "word" and not value.endswith(":"):
            return "UPDATE"
    return form or "UPDATE"


def uses_service(text: str) -> bool:
    """True when a SPARQL text has a ``SERVICE`` clause (a federated query: the engine would send a
    request to the named endpoint). Found by lexing, so ``SERVICE`` in a comment, a string or an IRI
    does not count, and no spelling (``service``, ``SERVICE SILENT``) slips through."""
    return any(kind == "word" and value.upper() == "SERVICE" for kind, value, _ in _tokens(text))


def _top_level(text: str) -> Iterable[tuple[str, str, int]]:
    """Tokens at brace depth 0, and each depth-0 ``{`` itself (as kind ``open``).

    A ``;`` inside parentheses (``GROUP_CONCAT(?x; separator=",")``) is reported as kind ``other``.
    """
    depth = 0
    parens = 0
    for kind, value, offset in _tokens(text):
        if kind == "lparen":
            parens += 1
        elif kind == "rparen":
            parens = max(parens - 1, 0)
        if kind == "semi" and parens:
            kind = "other"
        if kind == "open":
            if depth == 0:
                yield kind, value, offset
            depth += 1
        elif kind == "close":
            depth = max(depth - 1, 0)
        elif depth == 0:
            yield kind, value, offset


def projected_variables(text: str) -> tuple[str, ...] | None:
    """The variables a SELECT projects, in order (``?x`` and ``(… AS ?y)``); None for ``SELECT *``
    or another form."""
    if query_form(text) != "SELECT":
        return None
    names: list[str] = []
    started = False
    parens = 0
    previous = ""
    for kind, value, _ in _top_level(text):
        word = value.upper() if kind == "word" else ""
        if not started:
            started = word == "SELECT"
            continue
        if kind == "open" or word in ("WHERE", "FROM"):
            break
        if kind == "other" and value == "*" and parens == 0:
            return None
        if kind == "lparen":
            parens += 1
        elif kind == "rparen":
            parens -= 1
        elif kind == "var" and (parens == 0 or previous == "AS"):
            names.append(value[1:])
        previous = word or value
    return tuple(names)


def _top_groups(text: str) -> list[tuple[int, int, str]]:
    """Each top-level ``{ … }`` as (offset of ``{``, offset of its ``}``, the keyword(s) before it)."""
    groups: list[tuple[int, int, str]] = []
    depth = 0
    parens = 0
    opened = 0
    before = ""
    last_words: list[str] = []
    for kind, value, offset in _tokens(text):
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
    for kind, value, offset in _tokens(body):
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
    for index, (opened, closed, before) in enumerate(_top_groups(text)):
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


#: Prefixes written into Turtle and TriG exports (the vocabulary's namespaces, never data).
EXPORT_PREFIXES = {
    "mtrr": "https://w3id.org/mtrr#",
    "graph": "https://w3id.org/mtrr/graph/",
    "data": "https://w3id.org/mtrr/id/",
    "rdf": str(RDF),
    "rdfs": "http://www.w3.org/2000/01/rdf-schema#",
    "xsd": str(XSD),
    "owl": "http://www.w3.org/2002/07/owl#",
    "geo": "http://www.opengis.net/ont/geosparql#",
    "sosa": "http://www.w3.org/ns/sosa/",
    "prov": "http://www.w3.org/ns/prov#",
}


# --- RDF serialization formats by name (the back ends and ``mtrr kg`` share them).


@dataclass(frozen=True)
class RdfFormatInfo:
    """One serialization: its canonical name, the pyoxigraph format, its media type, dataset support."""

    name: str
    ox_format: ox.RdfFormat
    media_type: str
    datasets: bool


_FORMATS = {
    "nquads": RdfFormatInfo("nquads", ox.RdfFormat.N_QUADS, "application/n-quads", True),
    "trig": RdfFormatInfo("trig", ox.RdfFormat.TRIG, "application/trig", True),
    "ntriples": RdfFormatInfo("ntriples", ox.RdfFormat.N_TRIPLES, "application/n-triples", False),
    "turtle": RdfFormatInfo("turtle", ox.RdfFormat.TURTLE, "text/turtle", False),
    "jsonld": RdfFormatInfo("jsonld", ox.RdfFormat.JSON_LD, "application/ld+json", True),
    "xml": RdfFormatInfo("xml", ox.RdfFormat.RDF_XML, "application/rdf+xml", False),
}
_ALIASES = {
    "nq": "nquads",
    "n-quads": "nquads",
    "nt": "ntriples",
    "n-triples": "ntriples",
    "ttl": "turtle",
    "json-ld": "jsonld",
    "rdfxml": "xml",
    "rdf": "xml",
    "owl": "xml",
}

#: Names accepted by :func:`rdf_format` (canonical names and aliases).
FORMAT_NAMES = tuple(sorted([*_FORMATS, *_ALIASES]))


def rdf_format(name: str) -> RdfFormatInfo:
    """The format called ``name`` (``nquads``/``nq``, ``trig``, ``ntriples``/``nt``, ``turtle``/``ttl``,
    ``jsonld``, ``xml``); ConfigError naming it otherwise."""
    key = name.lower()
    info = _FORMATS.get(_ALIASES.get(key, key))
    if info is None:
        raise ConfigError(f"unknown RDF format {name!r}; use one of: {', '.join(sorted(_FORMATS))}")
    return info


def format_for_path(path: str) -> RdfFormatInfo:
    """The format implied by a file name's extension (``.ttl``, ``.nq``, ``.trig``, ``.jsonld``…);
    InputError when the extension names none."""
    suffix = path.rsplit(".", 1)[-1] if "." in path else ""
    try:
        return rdf_format(suffix)
    except ConfigError:
        raise InputError(
            f"cannot tell the RDF format of {path!r} from its extension; give --format"
        ) from None
