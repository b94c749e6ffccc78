"""One ``--format`` option everywhere, with the same names (issue 13 item 9): ``table``, ``json``,
``csv`` where the output is tabular, RDF names where it is RDF; the old spellings still work, with a
deprecation warning."""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from mtrr_kg.cli import main
from mtrr_kg.cli.output import RDF_FORMATS, FormatChoice
from tests.conftest import EXAMPLES
from tests.test_cli_exit_codes import data
from tests.test_docs import ALL

__all__ = ["data"]

NAMES = {"table", "json", "csv", *RDF_FORMATS}
FLEET = str(EXAMPLES / "fleet.ttl")


def test_every_output_option_is_format_with_the_same_names() -> None:
    wrong = []
    for path, cmd in ALL:
        for param in cmd.params:
            if not isinstance(param, click.Option) or param.hidden:
                continue
            if {"--json", "--output-format", "--fmt"} & set(param.opts):
                wrong.append(f"{path}: {param.opts}")
            if "--format" in param.opts:
                if not isinstance(param.type, FormatChoice):
                    wrong.append(f"{path} --format is not a FormatChoice")
                elif not set(param.type.choices) <= NAMES:
                    wrong.append(f"{path} --format {sorted(set(param.type.choices) - NAMES)}")
    assert wrong == []


def run(*args: str) -> click.testing.Result:
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


def test_deprecated_spellings_still_work_and_say_so(data: Path) -> None:
    text = run("validate", str(EXAMPLES / "plan-fig4.ttl"), "--fleet", FLEET, "--format", "text")
    assert (text.exit_code, text.stdout) == (0, "conforms: yes\n")
    assert "--format text is deprecated, use --format table" in text.stderr
    nq = run("kg", "export", "--format", "nq", "--data", str(data))
    assert nq.exit_code == 0 and "--format nq is deprecated, use --format nquads" in nq.stderr
    assert nq.stdout == run("kg", "export", "--format", "nquads", "--data", str(data)).stdout


@pytest.mark.parametrize(
    "args",
    [
        ["kg", "stats"],
        ["events", "relay"],
        ["report", "timings", "relay"],
        ["query", "analyst/vehicles"],
        ["query", "--list"],
    ],
    ids=lambda a: " ".join(a[:2]),
)
def test_tabular_commands_speak_table_json_and_csv(data: Path, args: list[str]) -> None:
    outputs = {}
    for fmt in ("table", "json", "csv"):
        result = run(*args, "--format", fmt, "--data", str(data))
        assert result.exit_code == 0, result.output
        outputs[fmt] = result.stdout
    json.loads(outputs["json"])
    rows = list(csv.reader(io.StringIO(outputs["csv"])))
    assert rows and len({len(r) for r in rows}) == 1  # a header and rectangular rows
    assert "┃" in outputs["table"]


def test_validate_csv_has_a_row_per_problem() -> None:
    result = run("validate", str(EXAMPLES / "plan-invalid-legacy.ttl"), "--fleet", FLEET, "--format", "csv")
    assert result.exit_code == 1
    rows = list(csv.DictReader(io.StringIO(result.stdout)))
    assert rows and rows[0]["constraint"].endswith("LegacyDecomposed") and rows[0]["vehicle"] == "PORTO1"


def test_construct_in_rdf_formats_and_rows_refuse_them(data: Path, tmp_path: Path) -> None:
    q = tmp_path / "c.rq"
    q.write_text("CONSTRUCT { ?s ?p ?o } WHERE { GRAPH ?g { ?s ?p ?o } } LIMIT 3\n")
    for fmt, marker in (("turtle", "@prefix"), ("ntriples", "> ."), ("jsonld", '"@id"')):
        result = run("query", "--file", str(q), "--format", fmt, "--data", str(data))
        assert result.exit_code == 0 and marker in result.stdout, (fmt, result.output)
    refused = run("query", "--file", str(q), "--format", "csv", "--data", str(data))
    assert refused.exit_code == 2 and "gives a graph" in refused.stderr
