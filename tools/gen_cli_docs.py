"""Regenerate docs/cli.md from the click command tree: `python tools/gen_cli_docs.py > docs/cli.md`.

tests/test_docs.py fails when a command is missing from docs/cli.md or has no help."""

from __future__ import annotations

import click

from mtrr_kg.cli import main

INTRO = """# The `mtrr` command

Every command is a thin layer over the library (`mtrr_kg`); library errors become one line on stderr
(`mtrr: error: …`), never a traceback. Store and broker options take `MTRR_*` environment variables
(`MTRR_DATA`, `MTRR_GRAPH`, `MTRR_HISTORY`, `MTRR_BROKER`, `MTRR_BROKER_USERNAME`; the broker password
only from `MTRR_BROKER_PASSWORD`).

## Exit codes

Every command, the operator commands included (the manager's reply says which kind of error it is):

- **0** done: the plan conforms, the mission started, the query answered (ASK: true);
- **1** refused or failed: the input was read and the answer is "no" (does not conform, refused, ASK
  false, nothing to abort), or a store, the broker or the manager failed while the command ran;
- **2** the command could not start: an unreadable or malformed input (file, option value, URL,
  query parameter), an unknown name (query, parameter, mission, vehicle, command, format), a store
  that does not exist, or a usage error.

Every non-zero exit says why, on stderr (or, for a plan that does not conform, the problems on stdout).
Commands that only read (`query`, `kg export`, `kg stats`, `events`, `report`) never create a store: a
data folder or store that does not exist is exit 2 naming its path. `tests/test_cli_exit_codes.py` and
`tests/test_cli_mission_codes.py` hold the table of each command's codes.

## Output formats

One `--format` option everywhere, with the same names: `table` (the default, for people: a table or
plain lines), `json` and `csv` (for programs) where the output is tabular, and `turtle`, `ntriples`,
`nquads`, `trig`, `jsonld`, `xml` where it is RDF. Old spellings still work and print a warning:
`text` (now `table`), `ttl`, `nt`, `nq`, and `--json` of the operator commands (now `--format json`).
Tables take the terminal's width (`COLUMNS`; 80 off a terminal): cells wrap, headers and names stay
whole.

This page is generated from the commands' own help (`python tools/gen_cli_docs.py > docs/cli.md`);
tests/test_docs.py fails when it is out of date.
"""


def walk(
    cmd: click.Command, path: list[str], ctx: click.Context
) -> list[tuple[list[str], click.Command, click.Context]]:
    out = [(path, cmd, ctx)]
    if isinstance(cmd, click.Group):
        for name in sorted(cmd.commands):
            sub = cmd.commands[name]
            out += walk(sub, [*path, name], click.Context(sub, info_name=name, parent=ctx))
    return out


def render() -> str:
    # Contexts chained from the root, as a real invocation builds them (help option names, command
    # paths), at a fixed width so that the page does not depend on the terminal it is generated in.
    root = click.Context(
        main,
        info_name="mtrr",
        terminal_width=80,
        max_content_width=80,
        **{k: v for k, v in main.context_settings.items() if k != "max_content_width"},
    )
    parts = [INTRO]
    for path, cmd, ctx in walk(main, ["mtrr"], root):
        if len(path) == 1:
            continue
        parts.append(f"\n## {' '.join(path)}\n\n```text\n{cmd.get_help(ctx)}\n```\n")
    return "".join(parts)


if __name__ == "__main__":
    print(render(), end="")
