"""Named SPARQL queries: ``queries/**/*.rq`` files loaded by name, their parameters bound safely.

Each file starts with a header comment (docs/queries.md)::

    # title: Where is every vehicle now
    # description: The latest state vector of each vehicle, read through the mtrr:currentState
    #   pointer (continuation lines are indented).
    # param: vehicle iri? Only this vehicle (optional: a trailing ? on the type)
    # kind: update        (only for SPARQL Update texts)

Parameter types: ``iri``, ``string``, ``integer``, ``decimal``, ``double``, ``dateTime``, ``boolean``,
and the named kinds ``vehicle``, ``mission`` and ``action``: IRIs that may also be given as a codename,
mission id or local name, resolved against the store by :mod:`mtrr_kg.resolve` when the query runs.
Values given as Python objects or strings are converted to RDF terms by declared type and handed to
the store as bindings: they are never formatted into the query text.

Queries are read-only unless explicitly allowed: :func:`run_select` and :func:`run_query` refuse a
text whose form is an update (found by lexing the text, so a comment or a string literal cannot fool
it), :func:`run_update` runs only texts declared ``# kind: update``.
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

from rdflib import Graph, Literal, URIRef
from rdflib.namespace import XSD
from rdflib.term import Node

from mtrr_kg import vocab
from mtrr_kg.errors import QueryError, QueryParameterError, UnknownQuery
from mtrr_kg.resources import queries_dir
from mtrr_kg.store.base import GraphStore, Row
from mtrr_kg.store.terms import check_iri, projected_variables, query_form, uses_service

__all__ = [
    "PARAM_TYPES",
    "NamedQuery",
    "Param",
    "list_queries",
    "load_query",
    "parse_query",
    "resolve_params",
    "run_query",
    "run_select",
    "run_update",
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


def _named(kind: str) -> Callable[[object], Node]:
    def convert(value: object) -> Node:
        if isinstance(value, str) and not isinstance(value, URIRef):
            from mtrr_kg.resolve import is_written_iri

            if not is_written_iri(value.strip()):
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
    text: str, name: str, source: Path | None = None, *, require_header: bool = True
) -> NamedQuery:
    """Parse a ``.rq`` text and its header comment into a :class:`NamedQuery`.

    Raises QueryError naming the query when the header lacks a title or description (unless
    ``require_header`` is False, as for ``mtrr query --file``), declares a parameter badly or one the
    text never uses, or when ``# kind: update`` disagrees with the text's form. Without a required
    header an update text is taken as one (``is_update``); it still runs only where updates are allowed.
    """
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
    title = " ".join(fields["title"]).strip()
    description = " ".join(fields["description"]).strip()
    if require_header and not (title and description):
        raise QueryError(
            f"query {name!r} ({source or 'text'}): the header needs '# title:' and '# description:'"
        )
    form = query_form(text)
    if kind == "update" and form != "UPDATE":
        raise QueryError(f"query {name!r} is declared '# kind: update' but is a {form} query")
    if kind == "query" and form == "UPDATE" and not require_header:
        kind = "update"  # a file run with mtrr query --file: the read-only guard still applies
    if kind == "query" and form == "UPDATE":
        raise QueryError(
            f"query {name!r} is a SPARQL Update", hint="declare it with '# kind: update' in its header"
        )
    seen: set[str] = set()
    for param in params:
        if param.name in seen:
            raise QueryError(f"query {name!r} declares parameter {param.name!r} twice")
        seen.add(param.name)
        if not re.search(rf"[?$]{param.name}\b", _strip_comments(text)):
            raise QueryError(f"query {name!r} declares parameter {param.name!r} but never uses ?{param.name}")
    return NamedQuery(name, title or name, description, tuple(params), text, kind == "update", source)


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
    return parse_query(path.read_text(encoding="utf-8"), clean, path)


def list_queries() -> list[NamedQuery]:
    """Every shipped named query, sorted by name. Raises QueryError for a file with a bad header."""
    root = _root()
    names = sorted(path.relative_to(root).with_suffix("").as_posix() for path in root.rglob("*.rq"))
    return [load_query(name) for name in names]


def _resolve(name_or_query: str | NamedQuery) -> NamedQuery:
    return name_or_query if isinstance(name_or_query, NamedQuery) else load_query(name_or_query)


def resolve_params(store: GraphStore, query: NamedQuery, params: dict[str, object]) -> dict[str, Node]:
    """Bind ``params`` for ``query`` on ``store``: names given to vehicle, mission and action parameters
    are resolved to IRIs first (:func:`mtrr_kg.resolve.resolve_values`), then every value is converted
    by its declared type (:meth:`NamedQuery.bind`). Raises QueryError naming the parameter."""
    kinds = {p.name: p.type for p in query.params}
    if any(kinds.get(name) in ("vehicle", "mission", "action") for name in params):
        from mtrr_kg.resolve import resolve_values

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
