"""The RDF-term boundary: rdflib ⇄ pyoxigraph conversion, checked serialization, RDF formats.

Every term that crosses into a SPARQL text or an N-Quads line goes through pyoxigraph's constructors,
which check it and serialize it (one set of rules, Oxigraph's, everywhere):

* :func:`to_ox` / :func:`from_ox` convert single terms between rdflib (the interface's model) and
  pyoxigraph (the embedded engine), caching the few IRIs and literals that repeat.
* :func:`sparql_term` serializes a term for a SPARQL text or an N-Quads line: an IRI that is not an
  absolute RFC 3987 IRI (spaces, ``<>"{}|^`\\``, control characters, no scheme) is refused with
  :class:`~mtrr_kg.errors.QueryError`, a language tag that is not BCP 47 likewise, and a literal's
  lexical form is escaped, so a bound value can never break out of the text it is placed in.
* :func:`rdf_format` / :func:`format_for_path`: the formats by the names the CLI uses, as
  pyoxigraph's :class:`~pyoxigraph.RdfFormat` (media types, dataset support, file extensions).

Binding parameters into texts is :mod:`mtrr_kg.store.binding`; what a text is (its form) is
:mod:`mtrr_kg.store.forms`. Their guards' names are re-exported here for older imports.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache

import pyoxigraph as ox
from rdflib import BNode, Literal, URIRef
from rdflib.namespace import RDF, XSD
from rdflib.term import Node

from mtrr_kg.errors import ConfigError, InputError, QueryError
from mtrr_kg.store.forms import QUERY_FORMS, projected_variables, query_form, uses_service
from mtrr_kg.store.lexer import UPDATE_KEYWORDS, keywords

__all__ = [
    "EXPORT_PREFIXES",
    "FORMAT_NAMES",
    "QUERY_FORMS",
    "UPDATE_KEYWORDS",
    "OxTerm",
    "RdfFormatInfo",
    "cached_literal",
    "check_iri",
    "check_variable",
    "format_for_path",
    "from_ox",
    "keywords",
    "nquads",
    "projected_variables",
    "query_form",
    "rdf_format",
    "sparql_term",
    "to_ox",
    "to_ox_graph",
    "to_ox_quad",
    "uses_service",
]

OxTerm = ox.NamedNode | ox.BlankNode | ox.Literal

_VAR_RE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
_XSD_STRING = str(XSD.string)
_RDF_LANGSTRING = str(RDF.langString)
_IRI_HINT = 'IRIs need a scheme (https:, urn:) and cannot hold spaces or any of <>"{}|^`\\'


@lru_cache(maxsize=4096)
def _named_node(value: str) -> ox.NamedNode:
    """The pyoxigraph IRI ``value`` (absolute, RFC 3987: pyoxigraph checks it); QueryError otherwise."""
    try:
        return ox.NamedNode(value)
    except (ValueError, TypeError) as exc:  # UnicodeEncodeError is a ValueError
        raise QueryError(f"not a valid absolute IRI: {value!r} ({exc})", hint=_IRI_HINT) from exc


def check_iri(value: str) -> str:
    """Return ``value`` if it is an absolute IRI that is safe in SPARQL and N-Quads, else raise QueryError."""
    _named_node(value)
    return value


@lru_cache(maxsize=4096)
def _uriref(value: str) -> URIRef:
    return URIRef(value)


def to_ox(term: Node) -> OxTerm:
    """Convert an rdflib term to pyoxigraph; QueryError for anything else (variables, quoted graphs),
    or for an IRI, language tag or blank node label that pyoxigraph refuses."""
    if isinstance(term, URIRef):
        return _named_node(str(term))
    try:
        if isinstance(term, Literal):
            lexical = str(term)
            if term.language:
                return ox.Literal(lexical, language=term.language)
            if term.datatype is not None and str(term.datatype) not in (_XSD_STRING, _RDF_LANGSTRING):
                return ox.Literal(lexical, datatype=_named_node(str(term.datatype)))
            return ox.Literal(lexical)
        if isinstance(term, BNode):
            return ox.BlankNode(str(term))
    except (ValueError, TypeError) as exc:
        raise QueryError(f"not a valid RDF term: {term!r} ({exc})") from exc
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
    if isinstance(term, BNode) and not allow_bnode:
        raise QueryError("a blank node cannot be bound as a query parameter; bind an IRI instead")
    if not isinstance(term, (URIRef, Literal, BNode)):
        raise QueryError(f"cannot serialize {term!r}: not an IRI, literal or blank node")
    return str(to_ox(term))


def nquads(quads: Iterable[tuple[Node, Node, Node, Node | None]]) -> str:
    """N-Quads text for ``quads`` (graph ``None`` → default graph), every term checked."""
    return "".join(f"{to_ox_quad(s, p, o, g)} .\n" for s, p, o, g in quads)


def check_variable(name: str) -> str:
    """Return ``name`` if it is a valid SPARQL variable name (without ``?``), else raise QueryError."""
    if not _VAR_RE.fullmatch(name):
        raise QueryError(f"not a valid parameter name: {name!r} (letters, digits and _ only)")
    return name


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


def _info(name: str, fmt: ox.RdfFormat) -> RdfFormatInfo:
    return RdfFormatInfo(name, fmt, fmt.media_type, fmt.supports_datasets)


# The names the CLI and the back ends use; media types and dataset support are pyoxigraph's.
_FORMATS = {
    info.name: info
    for info in (
        _info("nquads", ox.RdfFormat.N_QUADS),
        _info("trig", ox.RdfFormat.TRIG),
        _info("ntriples", ox.RdfFormat.N_TRIPLES),
        _info("turtle", ox.RdfFormat.TURTLE),
        _info("jsonld", ox.RdfFormat.JSON_LD),
        _info("xml", ox.RdfFormat.RDF_XML),
    )
}
_BY_FORMAT = {info.ox_format: info for info in _FORMATS.values()}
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
    """The format implied by a file name's extension (pyoxigraph's table: ``.ttl``, ``.nq``,
    ``.trig``, ``.jsonld``, ``.rdf``…; else a format name or alias: ``.owl``, ``.turtle``…);
    InputError when it names none of the formats above."""
    suffix = path.rsplit(".", 1)[-1].lower() if "." in path else ""
    fmt = ox.RdfFormat.from_extension(suffix) if suffix else None
    info = _BY_FORMAT.get(fmt) if fmt is not None else _FORMATS.get(_ALIASES.get(suffix, suffix))
    if info is None:
        raise InputError(f"cannot tell the RDF format of {path!r} from its extension; give --format")
    return info
