"""Regenerate docs/cli.md from the click command tree: `python tools/gen_cli_docs.py > docs/cli.md`.

tests/test_docs.py fails when a command is missing from docs/cli.md or has no help."""

from __future__ import annotations

import click

from mtrr_kg.cli import main

INTRO = """# The `mtrr` command

Every command is a thin layer over the library (`mtrr_kg`); library errors become one line on stderr
(`mtrr: error: …`) and a documented exit code: **0** success / conforms, **1** refused / does not
conform, **2** the input could not be read. Store and broker options take `MTRR_*` environment
variables (`MTRR_DATA`, `MTRR_GRAPH`, `MTRR_HISTORY`, `MTRR_BROKER`, `MTRR_BROKER_USERNAME`; the broker
password only from `MTRR_BROKER_PASSWORD`).

This page is generated from the commands' own help (`python tools/gen_cli_docs.py > docs/cli.md`).
"""


def walk(cmd: click.Command, path: list[str]) -> list[tuple[list[str], click.Command]]:
    out = [(path, cmd)]
    if isinstance(cmd, click.Group):
        for name in sorted(cmd.commands):
            out += walk(cmd.commands[name], [*path, name])
    return out


def render() -> str:
    parts = [INTRO]
    for path, cmd in walk(main, ["mtrr"]):
        if len(path) == 1:
            continue
        ctx = click.Context(cmd, info_name=" ".join(path))
        parts.append(f"\n## {' '.join(path)}\n\n```text\n{cmd.get_help(ctx)}\n```\n")
    return "".join(parts)


if __name__ == "__main__":
    print(render(), end="")
