"""``mtrr query``: run a named SPARQL query (or a file) against the graph store, or list them.

    mtrr query analyst/where-is-everyone
    mtrr query analyst/vehicle-track --param vehicle=https://… --param start=2026-03-01T12:00:00Z …
    mtrr query --file my.rq --format csv
    mtrr query --list
    mtrr query analyst/where-is-everyone --endpoint http://127.0.0.1:8080/sparql

When the default embedded store is locked by a running ``mtrr serve`` on the same data folder, a
read-only query goes to that manager's SPARQL endpoint (found through ``DATA/http.url``) instead.

Exit codes: 0 done (ASK: true); 1 the query or the store failed, or ASK answered false; 2 an input
(query file, ``--param`` syntax or value) could not be read, a name (query, parameter) is unknown, or
the store does not exist (a reading command never creates one).
"""

from __future__ import annotations

import csv
import io
import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TypeVar
from urllib.parse import urlsplit

import click
from rdflib import BNode, Graph, Literal, URIRef
from rdflib.term import Node
from rich.table import Table

from mtrr_kg import config, vocab
from mtrr_kg.cli.common import EXIT_FAILED, EXIT_INPUT, fail, handle_errors
from mtrr_kg.cli.output import format_option, render
from mtrr_kg.errors import InputError, StoreUnavailable
from mtrr_kg.queries import NamedQuery, list_queries, load_query, parse_query, run_query
from mtrr_kg.store.base import GraphStore, Row
from mtrr_kg.store.existing import require_graph_store
from mtrr_kg.store.graph import open_graph_store

F = TypeVar("F", bound=Callable[..., Any])

#: Prefixes used to shorten IRIs in table output (csv and json keep full IRIs).
SHORT_PREFIXES = (
    ("mtrr:", vocab.MTRR_NS),
    ("graph:", str(vocab.GRAPH)),
    ("data:", str(vocab.DATA)),
    ("xsd:", str(vocab.XSD)),
)


_TABULAR = ("table", "csv", "json")
_FORMATS = (*_TABULAR, "turtle", "ntriples", "jsonld")
#: --format → rdflib serializer for a CONSTRUCT's graph (table: Turtle, json: JSON-LD).
_GRAPH_SERIALIZERS = {
    "table": "turtle",
    "turtle": "turtle",
    "ntriples": "nt",
    "json": "json-ld",
    "jsonld": "json-ld",
}


def graph_options(func: F) -> F:
    """``--graph URL`` (``MTRR_GRAPH``) and ``--data DIR`` (``MTRR_DATA``): which graph store to open."""
    func = click.option(
        "--graph",
        "graph_url",
        envvar="MTRR_GRAPH",
        default=None,
        help="Graph store URL: oxigraph:PATH, memory:, oxigraph+http://HOST:PORT, virtuoso+http://…, "
        "fuseki+http://HOST:PORT/DS, sparql+http://… (docs/stores.md) [MTRR_GRAPH]; default: DATA/graph.",
    )(func)
    func = click.option(
        "--data",
        "data",
        envvar="MTRR_DATA",
        default=None,
        type=click.Path(file_okay=False, path_type=Path),
        help="Data folder holding the default embedded store [MTRR_DATA]; default: ./mtrr-data.",
    )(func)
    return func


def endpoint_option(func: F) -> F:
    """``--endpoint URL`` (``MTRR_ENDPOINT``): query a SPARQL endpoint, e.g. a running ``mtrr serve``."""
    return click.option(
        "--endpoint",
        envvar="MTRR_ENDPOINT",
        default=None,
        metavar="URL",
        help="Query this SPARQL endpoint instead of a store, e.g. http://127.0.0.1:8080/sparql (the "
        "endpoint of a running mtrr serve) [MTRR_ENDPOINT].",
    )(func)


def endpoint_store(url: str) -> GraphStore:
    """A store reading through the SPARQL endpoint at ``url``; InputError for a URL that is not http(s)."""
    if urlsplit(url).scheme not in ("http", "https") or not urlsplit(url).hostname:
        raise InputError(f"--endpoint {url!r}: expected an http(s) URL, e.g. http://127.0.0.1:8080/sparql")
    return open_graph_store(f"sparql+{url}")


def open_store(
    graph_url: str | None,
    data: Path | None,
    *,
    endpoint: str | None = None,
    read_only: bool = False,
    create: bool = False,
) -> GraphStore:
    """The store named by ``--endpoint``, ``--graph`` (or ``$MTRR_GRAPH``), or ``DATA/graph``.

    Unless ``create`` (a command that writes, ``mtrr kg load``), a missing embedded store is a
    MissingStore error naming its path, and nothing is created. With ``read_only``, a default
    embedded store locked by a running ``mtrr serve`` is read through that manager's endpoint (its
    URL is in ``DATA/http.url``), and the switch is said on stderr."""
    if endpoint is not None:
        if graph_url is not None:
            raise InputError("give --endpoint or --graph, not both")
        return endpoint_store(endpoint)
    folder = config.data_dir(data)
    url = config.graph_url(graph_url, data=folder)
    if not create:
        require_graph_store(url)
    try:
        return open_graph_store(url)
    except StoreUnavailable as exc:
        if graph_url is not None or not read_only or "lock" not in exc.message.lower():
            raise
        from mtrr_kg.web.server import running_url

        served = running_url(folder)
        if served is None:
            raise StoreUnavailable(
                f"the graph store {folder / 'graph'} is locked by a running manager, and it publishes no "
                f"endpoint ({folder / 'http.url'} is missing)",
                hint="start mtrr serve with its HTTP server (not --no-http), or give --endpoint URL",
            ) from exc
        click.echo(
            f"mtrr: the graph store {folder / 'graph'} is locked by a running manager; "
            f"querying its endpoint {served}/sparql",
            err=True,
        )
        return endpoint_store(f"{served}/sparql")


def parse_params(pairs: Sequence[str]) -> dict[str, str]:
    """``["k=v", …]`` → ``{"k": "v"}``; InputError naming a pair without ``=`` or given twice."""
    params: dict[str, str] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        name = name.strip()
        if not sep or not name:
            raise InputError(f"--param {pair!r}: write NAME=VALUE")
        if name in params:
            raise InputError(f"--param {name!r} given twice")
        params[name] = value
    return params


def short(term: Node) -> str:
    """A term as a table cell: IRIs shortened by the known prefixes, literals by their lexical form."""
    text = str(term)
    if isinstance(term, URIRef):
        for prefix, namespace in SHORT_PREFIXES:
            if text.startswith(namespace):
                return prefix + text[len(namespace) :]
    if isinstance(term, BNode):
        return f"_:{text}"
    return text


def json_value(term: Node) -> object:
    """A term as JSON: numbers and booleans as JSON values, everything else as its string."""
    if isinstance(term, Literal):
        value = term.toPython()
        if isinstance(value, bool | int | float) and not isinstance(value, Literal):
            return value
        if term.datatype is not None and str(term.datatype) == str(vocab.XSD.decimal):
            return float(str(term))
    return str(term)


def render_rows(rows: list[Row], columns: Sequence[str] | None, output: str) -> str:
    """Rows as a rich table, CSV (full IRIs, empty cells for unbound) or JSON (list of objects)."""
    if columns is None:
        seen: dict[str, None] = {}
        for row in rows:
            seen.update(dict.fromkeys(row))
        columns = list(seen)
    if output == "json":
        return json.dumps(
            [{k: json_value(v) for k, v in row.items()} for row in rows], indent=2, ensure_ascii=False
        )
    if output == "csv":
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(columns)
        for row in rows:
            writer.writerow([str(row[c]) if c in row else "" for c in columns])
        return buffer.getvalue().rstrip("\n")
    table = Table(show_lines=False, header_style="bold")
    for column in columns:
        table.add_column(column, overflow="fold")
    for row in rows:
        table.add_row(*(short(row[c]) if c in row else "" for c in columns))
    return render(table, f"{len(rows)} row{'s' if len(rows) != 1 else ''}")


def render_list(queries: list[NamedQuery], output: str) -> str:
    """The named queries as a table, CSV or JSON (name, kind, title, parameters)."""

    def params(q: NamedQuery) -> str:
        return " ".join(f"{p.name}:{p.type}{'?' if p.optional else ''}" for p in q.params)

    if output == "json":
        return json.dumps(
            [
                {
                    "name": q.name,
                    "form": q.form,
                    "title": q.title,
                    "description": q.description,
                    "params": [
                        {"name": p.name, "type": p.type, "optional": p.optional, "description": p.description}
                        for p in q.params
                    ],
                }
                for q in queries
            ],
            indent=2,
            ensure_ascii=False,
        )
    if output == "csv":
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["name", "form", "title", "params"])
        for q in queries:
            writer.writerow([q.name, q.form, q.title, params(q)])
        return buffer.getvalue().rstrip("\n")
    table = Table(header_style="bold")
    table.add_column("name", no_wrap=True)  # kept whole: it is what one types next
    for column in ("form", "title", "params"):
        table.add_column(column, overflow="fold")
    for q in queries:
        table.add_row(q.name, q.form, q.title, params(q))
    return render(table)


@click.command("query")
@click.argument("name", required=False)
@click.option(
    "--param", "-p", "params", multiple=True, metavar="NAME=VALUE", help="A parameter value (repeatable)."
)
@click.option(
    "--file",
    "-f",
    "query_file",
    type=click.Path(path_type=Path, dir_okay=False),
    help="Run the SPARQL in this file instead of a named query (its header is optional).",
)
@click.option("--list", "list_all", is_flag=True, help="List the named queries and their parameters.")
@format_option(
    *_FORMATS,
    help="SELECT results and the list: table, csv or json; a CONSTRUCT's graph: turtle (also for "
    "table), ntriples, or jsonld (also for json); an ASK: true/false, or JSON with json.",
)
@click.option("--allow-update", is_flag=True, help="Allow a SPARQL Update to run (read-only otherwise).")
@click.option(
    "--allow-service",
    is_flag=True,
    help="Allow SERVICE clauses (federated queries: the station sends requests to the endpoints "
    "they name). Refused otherwise.",
)
@endpoint_option
@graph_options
@handle_errors
def command(
    name: str | None,
    params: tuple[str, ...],
    query_file: Path | None,
    list_all: bool,
    output_format: str,
    allow_update: bool,
    allow_service: bool,
    endpoint: str | None,
    graph_url: str | None,
    data: Path | None,
) -> None:
    """Run the named query NAME (e.g. analyst/where-is-everyone) or --file Q.rq on the graph store.

    Parameters are given as --param NAME=VALUE and converted by the types the query declares;
    they are bound, never pasted into the query text. A SERVICE clause is refused unless
    --allow-service is given. Exit status: 0 done (ASK true), 1 the query or
    the store failed (ASK false), 2 an input could not be read.
    """
    output = output_format
    if list_all:
        if output not in _TABULAR:
            fail(f"--format {output} is for a CONSTRUCT's graph; the list is table, csv or json", EXIT_INPUT)
        click.echo(render_list(list_queries(), output))
        return
    if (name is None) == (query_file is None):
        fail("give a query NAME or --file Q.rq (mtrr query --list shows the names)", EXIT_INPUT)
    if query_file is not None:
        try:
            text = query_file.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read the query file {query_file}: {exc}") from exc
        query = parse_query(text, str(query_file), query_file, require_header=False)
    else:
        assert name is not None
        query = load_query(name)
    values = parse_params(params)
    _check_format(query, output)
    with open_store(graph_url, data, endpoint=endpoint, read_only=not allow_update) as store:
        result = run_query(store, query, allow_update=allow_update, allow_service=allow_service, **values)
        if query.is_update or query.form == "UPDATE":
            store.flush()
    if result is None:
        click.echo(f"update {query.name} applied", err=True)
    elif isinstance(result, bool):
        click.echo(json.dumps(result) if output == "json" else str(result).lower())
        if not result:
            raise SystemExit(EXIT_FAILED)
    elif isinstance(result, Graph):
        click.echo(result.serialize(format=_GRAPH_SERIALIZERS.get(output, "turtle")).rstrip("\n"))
    else:
        click.echo(render_rows(result, query.variables, output))


def _check_format(query: NamedQuery, output: str) -> None:
    """Exit 2 before running anything when ``--format`` does not fit what the query returns."""
    if query.form in ("CONSTRUCT", "DESCRIBE") and output == "csv":
        fail(f"query {query.name} gives a graph: use --format turtle, ntriples or jsonld", EXIT_INPUT)
    if query.form == "SELECT" and output not in _TABULAR:
        fail(f"query {query.name} gives rows: use --format table, csv or json, not {output}", EXIT_INPUT)
