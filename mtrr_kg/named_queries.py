"""Named SPARQL queries: ``queries/**/*.rq`` files loaded by name, their headers and parameter types.

Running them (name resolution, binding, the read-only guard) is :mod:`mtrr_kg.queries`, which also
re-exports everything here.

Each file starts with a header comment (docs/queries.md)::

    # title: Where is every vehicle now
    # description: The latest state vector of each vehicle, read through the mtrr:currentState
    #   pointer (continuation lines are indented).
    # param: vehicle iri? Only this vehicle (optional: a trailing ? on the type)
    # kind: update        (only for SPARQL Update texts)

Parameter types: ``iri``, ``string``, ``integer``, ``decimal``, ``double``, ``dateTime``, ``boolean``,
and the named kinds ``vehicle``, ``mission`` and ``action``: IRIs that may also be given as a codename,
mission id or local name, resolved against the store by :mod:`mtrr_kg.resolve` when the query runs
(:mod:`mtrr_kg.queries`).
Values given as Python objects or strings are converted to RDF terms by declared type and handed to
the store as bindings: they are never formatted into the query text.
"""

from __future__ import annotations

import datetime as dt
import difflib
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from decimal import Decimal, InvalidOperation
from functools import cache
from pathlib import Path

from rdflib import Literal, URIRef
from rdflib.namespace import XSD
from rdflib.term import Node

from mtrr_kg import vocab
from mtrr_kg.errors import QueryError, QueryParameterError, UnknownQuery
from mtrr_kg.resources import queries_dir
from mtrr_kg.store.terms import check_iri, projected_variables, query_form

__all__ = [
    "PARAM_TYPES",
    "PREFIXES",
    "NamedQuery",
    "Param",
    "is_written_iri",
    "list_queries",
    "load_query",
    "parse_query",
]

#: Declared parameter types and what they become.
PARAM_TYPES = (
    "iri",
    "string",
    "integer",
    "decimal",
    "double",
    "dateTime",
    "boolean",
    "vehicle",
    "mission",
    "action",
)

#: Prefixes accepted in ``iri`` parameter values (``mtrr:AUV``), besides full IRIs.
PREFIXES = {
    "mtrr": vocab.MTRR_NS,
    "data": str(vocab.DATA),
    "graph": str(vocab.GRAPH),
    "xsd": str(XSD),
    "rdf": str(vocab.RDF),
    "rdfs": str(vocab.RDFS),
}

_FIELD_RE = re.compile(r"#\s*(title|description|param|kind)\s*:\s*(.*)$")
_PARAM_RE = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)\s+([A-Za-z]+)(\??)\s*(.*)$")
_NAME_RE = re.compile(r"[A-Za-z0-9_\-]+(/[A-Za-z0-9_\-]+)*")
_TRUE = {"true", "1", "yes"}
_FALSE = {"false", "0", "no"}


@dataclass(frozen=True)
class Param:
    """One declared parameter: its variable name (without ``?``), type, description, optionality."""

    name: str
    type: str
    description: str
    optional: bool = False

    def to_term(self, value: object) -> Node:
        """Convert ``value`` (a Python value, a string, or an rdflib term) to this parameter's RDF term.

        Raises QueryParameterError (a QueryError) naming the parameter when the value does not fit the type.
        """
        if isinstance(value, str):
            try:
                value.encode("utf-8")
            except UnicodeEncodeError:
                # A lone surrogate (e.g. undecodable bytes on the command line) cannot be sent to any
                # store: refuse it here, with the parameter's name, instead of failing in the driver.
                raise QueryParameterError(
                    f"parameter {self.name!r} ({self.type}): {value!r} is not valid UTF-8"
                ) from None
        try:
            return _CONVERTERS[self.type](value)
        except QueryError as exc:
            raise QueryParameterError(
                f"parameter {self.name!r} ({self.type}): {exc.message}", hint=exc.hint
            ) from None
        except (ValueError, TypeError, InvalidOperation, ArithmeticError):
            raise QueryParameterError(
                f"parameter {self.name!r} ({self.type}): {value!r} is not a valid {self.type}"
            ) from None


@dataclass(frozen=True)
class NamedQuery:
    """A SPARQL text with its header: ``name`` (``analyst/where-is-everyone``), ``title``,
    ``description``, declared ``params``, the ``text`` itself, and ``is_update``."""

    name: str
    title: str
    description: str
    params: tuple[Param, ...]
    text: str
    is_update: bool
    source: Path | None = field(default=None, compare=False)

    @property
    def form(self) -> str:
        """``SELECT``, ``ASK``, ``CONSTRUCT``, ``DESCRIBE`` or ``UPDATE``."""
        return query_form(self.text)

    @property
    def variables(self) -> tuple[str, ...] | None:
        """The SELECT's projected variable names in order (for table columns); None for ``SELECT *``
        or a form other than SELECT."""
        return projected_variables(self.text)

    def param(self, name: str) -> Param:
        """The declared parameter ``name``; QueryError naming the declared ones otherwise."""
        for param in self.params:
            if param.name == name:
                return param
        declared = ", ".join(p.name for p in self.params) or "none"
        raise UnknownQuery(f"query {self.name!r} has no parameter {name!r} (declared: {declared})")

    def bind(self, **values: object) -> dict[str, Node]:
        """Validate and convert parameter values to RDF terms by declared type.

        ``None`` counts as not given. Raises QueryError naming an unknown parameter, a missing
        required one, or a value of the wrong type.
        """
        bindings: dict[str, Node] = {}
        for name, value in values.items():
            param = self.param(name)
            if value is not None:
                bindings[name] = param.to_term(value)
        missing = [p.name for p in self.params if not p.optional and p.name not in bindings]
        if missing:
            raise QueryParameterError(
                f"query {self.name!r} needs parameter(s) {', '.join(missing)}",
                hint="; ".join(
                    f"{p.name} ({p.type}): {p.description}" for p in self.params if p.name in missing
                ),
            )
        return bindings


# --- converters by declared type
def _iri(value: object) -> Node:
    if isinstance(value, URIRef):
        return URIRef(check_iri(str(value)))
    if not isinstance(value, str):
        raise TypeError(value)
    prefix, sep, local = value.partition(":")
    if sep and prefix in PREFIXES and not local.startswith("//"):
        value = PREFIXES[prefix] + local
    return URIRef(check_iri(value))


def _typed(value: object, datatype: URIRef) -> Literal | None:
    if isinstance(value, Literal):
        if value.datatype == datatype:
            return value
        raise QueryError(f"{value!r} is not an {datatype.split('#')[-1]} literal")
    return None


def _string(value: object) -> Node:
    if isinstance(value, Literal) and (value.datatype in (None, XSD.string) or value.language):
        return value
    if not isinstance(value, str):
        raise TypeError(value)
    return Literal(value)


def _integer(value: object) -> Node:
    literal = _typed(value, XSD.integer)
    if literal is not None:
        return literal
    if isinstance(value, bool) or not isinstance(value, (int, str)):
        raise TypeError(value)
    return Literal(int(value.strip()) if isinstance(value, str) else value)


def _decimal(value: object) -> Node:
    literal = _typed(value, XSD.decimal)
    if literal is not None:
        return literal
    if isinstance(value, bool) or not isinstance(value, (int, float, str, Decimal)):
        raise TypeError(value)
    number = Decimal(repr(value)) if isinstance(value, float) else Decimal(str(value).strip())
    if not number.is_finite():
        raise ValueError(value)
    return Literal(number)


def _double(value: object) -> Node:
    literal = _typed(value, XSD.double)
    if literal is not None:
        return literal
    if isinstance(value, bool) or not isinstance(value, (int, float, str, Decimal)):
        raise TypeError(value)
    return Literal(float(value.strip()) if isinstance(value, str) else float(value))


def _datetime(value: object) -> Node:
    literal = _typed(value, XSD.dateTime)
    if literal is not None:
        return literal
    if isinstance(value, str):
        text = value.strip()
        value = dt.datetime.fromisoformat(text[:-1] + "+00:00" if text.endswith(("Z", "z")) else text)
    if not isinstance(value, dt.datetime):
        raise TypeError(value)
    if value.tzinfo is None:
        raise QueryError(f"{value.isoformat()!r} has no time zone; give one, e.g. 2026-03-01T12:00:00Z")
    # Bound in UTC, so queries may read the lexical form (the track-bucket key is a UTC prefix).
    return Literal(value.astimezone(dt.UTC))


def _boolean(value: object) -> Node:
    literal = _typed(value, XSD.boolean)
    if literal is not None:
        return literal
    if isinstance(value, bool):
        return Literal(value)
    if isinstance(value, str) and value.strip().lower() in _TRUE | _FALSE:
        return Literal(value.strip().lower() in _TRUE)
    raise ValueError(value)


def is_written_iri(value: str) -> bool:
    """Whether ``value`` is written as an IRI (absolute, or with a known prefix) rather than a name."""
    prefix, sep, rest = value.partition(":")
    if not sep:
        return False
    return prefix in PREFIXES or rest.startswith("//") or prefix.lower() in ("urn", "tag", "mailto")


def _named(kind: str) -> Callable[[object], Node]:
    def convert(value: object) -> Node:
        if isinstance(value, str) and not isinstance(value, URIRef) and not is_written_iri(value.strip()):
            raise QueryError(
                f"{value!r} is a {kind} name, not an IRI",
                hint="run the query through run_query/run_select (they resolve names), or give the IRI",
            )
        return _iri(value)

    return convert


_CONVERTERS = {
    "iri": _iri,
    "vehicle": _named("vehicle"),
    "mission": _named("mission"),
    "action": _named("action"),
    "string": _string,
    "integer": _integer,
    "decimal": _decimal,
    "double": _double,
    "dateTime": _datetime,
    "boolean": _boolean,
}


# --- parsing and loading
def parse_query(
    text: str, name: str, source: Path | None = None, *, require_header: bool = True, check_form: bool = True
) -> NamedQuery:
    """Parse a ``.rq`` text and its header comment into a :class:`NamedQuery`.

    Raises QueryError naming the query when the header lacks a title or description (unless
    ``require_header`` is False, as for ``mtrr query --file``), declares a parameter badly or one the
    text never uses, or when ``# kind: update`` disagrees with the text's form. Without a required
    header an update text is taken as one (``is_update``); it still runs only where updates are allowed.
    ``check_form=False`` trusts the declared kind without parsing the text (the shipped catalogue:
    ``tests/test_queries.py`` checks every shipped query against its parsed form, and parsing all of
    them with rdflib's SPARQL parser would cost ~0.4 s per process).
    """
    fields, params, kind = _parse_header(text, name)
    title = " ".join(fields["title"]).strip()
    description = " ".join(fields["description"]).strip()
    if require_header and not (title and description):
        raise QueryError(
            f"query {name!r} ({source or 'text'}): the header needs '# title:' and '# description:'"
        )
    if check_form or not require_header:
        kind = _checked_kind(kind, query_form(text), name, require_header)
    _check_params(params, text, name)
    return NamedQuery(name, title or name, description, tuple(params), text, kind == "update", source)


def _parse_header(text: str, name: str) -> tuple[dict[str, list[str]], list[Param], str]:
    """(title and description lines, declared parameters, declared kind) of a query's header."""
    fields: dict[str, list[str]] = {"title": [], "description": []}
    params: list[Param] = []
    kind = "query"
    last = ""
    for raw in text.splitlines():
        line = raw.strip()
        if not line:
            continue
        if not line.startswith("#"):
            break
        match = _FIELD_RE.match(line)
        if match is None:
            continue_text = line.lstrip("#").strip()
            if last in ("title", "description") and continue_text:
                fields[last].append(continue_text)
            continue
        key, value = match.group(1), match.group(2).strip()
        last = key
        if key == "param":
            params.append(_parse_param(value, name))
        elif key == "kind":
            if value not in ("query", "update"):
                raise QueryError(f"query {name!r}: kind must be 'query' or 'update', not {value!r}")
            kind = value
        else:
            fields[key].append(value)
    return fields, params, kind


def _checked_kind(kind: str, form: str, name: str, require_header: bool) -> str:
    """The query's kind once checked against its text's form (QueryError when they disagree)."""
    if kind == "update" and form != "UPDATE":
        raise QueryError(f"query {name!r} is declared '# kind: update' but is a {form} query")
    if kind == "query" and form == "UPDATE" and not require_header:
        return "update"  # a file run with mtrr query --file: the read-only guard still applies
    if kind == "query" and form == "UPDATE":
        raise QueryError(
            f"query {name!r} is a SPARQL Update", hint="declare it with '# kind: update' in its header"
        )
    return kind


def _check_params(params: list[Param], text: str, name: str) -> None:
    """QueryError for a parameter declared twice, or declared and never used in the text."""
    seen: set[str] = set()
    for param in params:
        if param.name in seen:
            raise QueryError(f"query {name!r} declares parameter {param.name!r} twice")
        seen.add(param.name)
        if not re.search(rf"[?$]{param.name}\b", _strip_comments(text)):
            raise QueryError(f"query {name!r} declares parameter {param.name!r} but never uses ?{param.name}")


def _strip_comments(text: str) -> str:
    return "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))


def _parse_param(value: str, name: str) -> Param:
    match = _PARAM_RE.match(value)
    if match is None:
        raise QueryError(f"query {name!r}: bad '# param: {value}' (write: name type description)")
    pname, ptype, optional, description = match.groups()
    if ptype not in PARAM_TYPES:
        raise QueryError(
            f"query {name!r}: parameter {pname!r} has unknown type {ptype!r}; "
            f"use one of {', '.join(PARAM_TYPES)}"
        )
    return Param(pname, ptype, description.strip(), optional == "?")


def _root() -> Path:
    return queries_dir()


@cache
def load_query(name: str) -> NamedQuery:
    """The named query ``name`` (``"analyst/where-is-everyone"``, ``.rq`` optional), parsed once.

    Raises UnknownQuery (a QueryError) naming it, with close matches, when there is no such query.
    """
    clean = name[:-3] if name.endswith(".rq") else name
    if not _NAME_RE.fullmatch(clean):
        raise UnknownQuery(f"not a query name: {name!r} (e.g. analyst/where-is-everyone)")
    path = _root() / f"{clean}.rq"
    if not path.is_file():
        known = [q.name for q in list_queries()]
        close = difflib.get_close_matches(clean, known, n=3, cutoff=0.5)
        raise UnknownQuery(
            f"no query named {name!r}",
            hint=f"did you mean {', '.join(close)}?" if close else "mtrr query --list shows them all",
        )
    return parse_query(path.read_text(encoding="utf-8"), clean, path, check_form=False)


def list_queries() -> list[NamedQuery]:
    """Every shipped named query, sorted by name. Raises QueryError for a file with a bad header."""
    root = _root()
    names = sorted(path.relative_to(root).with_suffix("").as_posix() for path in root.rglob("*.rq"))
    return [load_query(name) for name in names]
