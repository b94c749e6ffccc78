"""``mtrr kg``: load RDF into the graph store, export it, and show what it holds.

    mtrr kg load fleet.ttl --graph-name graph:fleet
    mtrr kg export --format nquads -o backup.nq
    mtrr kg export --format turtle --graph-name graph:fleet
    mtrr kg stats [--history sqlite:///mtrr-data/history.sqlite]

Exit codes: 0 done; 1 the store failed or refused; 2 an input (file, option, IRI, URL) could not be
read, or (export, stats) the store does not exist: only ``load`` creates one.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import click
from rdflib import URIRef
from rich.table import Table

from mtrr_kg import redaction
from mtrr_kg.cli.common import handle_errors
from mtrr_kg.cli.output import RDF_FORMATS, format_option, render
from mtrr_kg.cli.query import graph_options, open_store, short
from mtrr_kg.errors import ConfigError, HistoryError, InputError, MtrrError
from mtrr_kg.queries import Param, run_select
from mtrr_kg.store.existing import require_history
from mtrr_kg.store.terms import format_for_path, rdf_format

_GRAPH_NAME = Param("graph-name", "iri", "a named graph")


def _graph_name(value: str | None) -> URIRef | None:
    """``--graph-name`` as an IRI (full, or ``graph:fleet``/``mtrr:…`` prefixed), checked."""
    if value is None:
        return None
    term = _GRAPH_NAME.to_term(value)
    assert isinstance(term, URIRef)
    return term


@click.group("kg")
def command() -> None:
    """Load, export and inspect the knowledge graph store."""


@command.command("load")
@click.argument("file", type=click.Path(path_type=Path, dir_okay=False))
@click.option(
    "--graph-name",
    "graph_name",
    default=None,
    metavar="IRI",
    help="Named graph for triple formats (Turtle, N-Triples…), e.g. graph:fleet.",
)
@format_option(*RDF_FORMATS, default=None, help="RDF format of FILE; default: from the file extension.")
@graph_options
@handle_errors
def load(
    file: Path, graph_name: str | None, output_format: str | None, graph_url: str | None, data: Path | None
) -> None:
    """Load an RDF FILE into the graph store in one transaction (per graph on remote stores); the
    store is created when it does not exist yet."""
    info = rdf_format(output_format) if output_format else format_for_path(file.name)
    graph = _graph_name(graph_name)
    try:
        content = file.read_bytes()
    except OSError as exc:
        raise InputError(f"cannot read {file}: {exc}") from exc
    with open_store(graph_url, data, create=True) as store:
        before = store.count(graph) if graph is not None else store.count()
        store.load(content, info.name, graph)
        store.flush()
        after = store.count(graph) if graph is not None else store.count()
    where = f"graph {graph}" if graph is not None else "the store"
    click.echo(f"loaded {file} ({info.name}): {after - before} new quads in {where}, {after} in all")


@command.command("export")
@format_option(
    *RDF_FORMATS,
    default="nquads",
    help="turtle, ntriples and xml hold one graph (give --graph-name); nquads, trig, jsonld hold all.",
)
@click.option("--graph-name", "graph_name", default=None, metavar="IRI", help="Export only this named graph.")
@click.option(
    "-o",
    "--output",
    "output",
    type=click.Path(path_type=Path, dir_okay=False),
    default=None,
    help="Write to this file (default: standard output).",
)
@graph_options
@handle_errors
def export(
    output_format: str,
    graph_name: str | None,
    output: Path | None,
    graph_url: str | None,
    data: Path | None,
) -> None:
    """Export the whole store, or one named graph, as RDF."""
    graph = _graph_name(graph_name)
    with open_store(graph_url, data) as store:
        content = store.export(output_format, graph)
    if output is None:
        click.echo(content.decode("utf-8"), nl=False)
        return
    try:
        output.write_bytes(content)
    except OSError as exc:
        raise MtrrError(f"cannot write {output}: {exc}") from exc
    click.echo(f"exported {len(content)} bytes to {output}", err=True)


def history_counts(url: str) -> dict[str, int]:
    """Rows per table of the relational history at ``url`` (SQLAlchemy), read-only and generic;
    MissingStore when it is a SQLite file that does not exist (it is not created)."""
    import sqlalchemy as sa

    require_history(url)
    try:
        engine = sa.create_engine(url)
    except (sa.exc.ArgumentError, ImportError, ValueError) as exc:
        raise ConfigError(f"bad history URL {url!r}: {exc}") from exc
    try:
        with engine.connect() as connection:
            names = sa.inspect(connection).get_table_names()
            return {
                name: int(
                    connection.execute(sa.select(sa.func.count()).select_from(sa.table(name))).scalar_one()
                )
                for name in sorted(names)
            }
    except sa.exc.SQLAlchemyError as exc:
        raise HistoryError(f"cannot read the history {url}: {exc}") from exc
    finally:
        engine.dispose()


@command.command("stats")
@click.option(
    "--history",
    "history_url",
    envvar="MTRR_HISTORY",
    default=None,
    help="Also count the rows of this history database, per table (SQLAlchemy URL) [MTRR_HISTORY].",
)
@format_option("table", "json", "csv", help="csv: one row per named graph (and history table).")
@graph_options
@handle_errors
def stats(history_url: str | None, output_format: str, graph_url: str | None, data: Path | None) -> None:
    """Quads per named graph (and history rows per table with --history). A store that does not
    exist is an error (exit 2), never created."""
    output = output_format
    with open_store(graph_url, data, read_only=True) as store:
        url = store.url
        # The back ends' graph_sizes() leaves out a server's own graphs (Virtuoso's system graphs).
        graph_sizes = getattr(store, "graph_sizes", None)
        if callable(graph_sizes):
            counted = {str(graph): int(count) for graph, count in graph_sizes().items()}
        else:
            counted = {
                str(r["graph"]): int(str(r["quads"])) for r in run_select(store, "analyst/graph-sizes")
            }
        total = store.count()
    sizes = dict(sorted(counted.items(), key=lambda item: (-item[1], item[0])))
    named = sum(sizes.values())
    history = history_counts(history_url) if history_url else None
    if output == "json":
        payload: dict[str, object] = {
            "store": url,
            "total": total,
            "default_graph": total - named,
            "graphs": sizes,
        }
        if history is not None:
            payload["history"] = history
        click.echo(json.dumps(payload, indent=2))
        return
    if output == "csv":
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="\n")
        writer.writerow(["store", "name", "count"])
        for name, count in sizes.items():
            writer.writerow(["graph", name, count])
        writer.writerow(["graph", "", total - named])  # the default graph
        for name, count in (history or {}).items():
            writer.writerow(["history", name, count])
        click.echo(buffer.getvalue().rstrip("\n"))
        return
    table = Table(title=f"graph store {url}", header_style="bold")
    table.add_column("named graph", overflow="fold")
    table.add_column("quads", justify="right")
    for name, count in sizes.items():
        table.add_row(short(URIRef(name)), f"{count:,}")
    if total - named:
        table.add_row("(default graph)", f"{total - named:,}")
    table.add_row("total", f"{total:,}", style="bold")
    tables = [table]
    if history is not None:
        rows_table = Table(title=f"history {redaction.url(history_url or '')}", header_style="bold")
        rows_table.add_column("table")
        rows_table.add_column("rows", justify="right")
        for name, count in history.items():
            rows_table.add_row(name, f"{count:,}")
        tables.append(rows_table)
    click.echo(render(*tables))
