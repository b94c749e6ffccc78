"""The ``mtrr`` command: a thin layer over the library.

Each sub-module defines one command or group (a top-level ``command``, or several named in
:data:`COMMANDS`). Commands parse options, call one library function and render its result; errors
are turned into clear messages and documented exit codes by :func:`mtrr_kg.cli.common.handle_errors`.

A command's module is imported only when that command runs (or its help is asked for): ``mtrr
--help`` lists the commands from :data:`COMMANDS` alone, so it loads neither RDF, SHACL, SQL, MQTT nor
the web stack. ``tests/test_cli_lazy.py`` holds the table to the modules (every command listed, each
summary its command's own first paragraph) and checks what ``mtrr --help`` imports.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, MutableMapping
from typing import NamedTuple

import click

from mtrr_kg import __version__


class LazyCommand(NamedTuple):
    """Where a subcommand lives, and what ``mtrr --help`` says of it without importing it."""

    module: str  # under mtrr_kg.cli
    attribute: str  # the click command in that module
    summary: str  # the first paragraph of the command's help, as in its docstring


#: Every subcommand of ``mtrr``: name → where it lives and its one-paragraph summary.
COMMANDS: dict[str, LazyCommand] = {
    "validate": LazyCommand(
        "validate", "command", "Validate a mission PLAN against the shapes, the ontology and a fleet."
    ),
    "mission": LazyCommand(
        "mission",
        "command",
        "Start, inspect, abort, pause, resume, reassign and edit missions on a running `mtrr serve`.",
    ),
    "fleet": LazyCommand(
        "fleet",
        "command",
        "The fleet registry of a running `mtrr serve`: load, list, show, remove vehicles, and their "
        "availability (docs/fleet.md).",
    ),
    "query": LazyCommand(
        "query",
        "command",
        "Run the named query NAME (e.g. analyst/where-is-everyone) or --file Q.rq on the graph store.",
    ),
    "kg": LazyCommand("kg", "command", "Load, export and inspect the knowledge graph store."),
    "events": LazyCommand(
        "events",
        "command",
        "List MISSION's events, oldest first: vehicle event reports and inferred events.",
    ),
    "watch": LazyCommand(
        "watch",
        "command",
        "Print the notifications of a running `mtrr serve` as they come, one line each: missions "
        "started, refused, paused, aborted and ended, task failures, vehicle events, inferred events "
        "raised and cleared, reassignment proposals, refused reports. Reads mtrr/operator/notifications; "
        "sends nothing. Exit 0 when stopped (Ctrl-C, --count, --duration).",
    ),
    "report": LazyCommand("report", "command", "Reports over the history."),
    "serve": LazyCommand(
        "serve", "command", "Run the mission manager: vehicles and operator talk to it over the broker."
    ),
    "console": LazyCommand(
        "console",
        "command",
        "Open the operator console of a running `mtrr serve` (or `mtrr demo --http`) in the default "
        "browser; prints its URL, and only prints it when there is no browser to open.",
    ),
    "sim": LazyCommand(
        "sim",
        "command",
        "Simulate the vehicles of FLEET on a broker: they take tasks on mtrr/vehicles/{v}/tasks, obey "
        "mtrr/vehicles/{v}/control, and report task status, state vectors (with plume salinity) and "
        "events, exactly as real vehicles would. Stops on Ctrl-C or after --duration.",
    ),
    "bridge": LazyCommand(
        "bridge", "command", "Bridges between the manager's protocol and a vehicle's own (MAVLink)."
    ),
    "demo": LazyCommand(
        "demo",
        "command",
        "Run the example plans end to end: embedded graph, SQLite history, in-process bus, and the four "
        "trial vehicles simulated (AUVs NTNU, PORTO1, PORTO2; USV MAROB).",
    ),
    "import": LazyCommand(
        "interchange",
        "import_command",
        "Turn a QGroundControl or Neptus plan into a plan graph (Turtle) in our vocabulary.",
    ),
    "export": LazyCommand(
        "interchange", "export_command", "Write a mission's plan as a QGroundControl or Neptus file."
    ),
}


class LazyCommands(MutableMapping[str, click.Command]):
    """A group's ``commands`` mapping that imports a command's module on first access.

    Names and membership come from the table alone; reading a value (``commands[name]``, ``.get``,
    ``.items()``) imports the module that defines it. Commands added later are held as given."""

    def __init__(self, table: dict[str, LazyCommand]) -> None:
        self._table = dict(table)
        self._loaded: dict[str, click.Command] = {}

    def __getitem__(self, name: str) -> click.Command:
        loaded = self._loaded.get(name)
        if loaded is not None:
            return loaded
        entry = self._table[name]  # KeyError for an unknown name, as a dict
        module = importlib.import_module(f"mtrr_kg.cli.{entry.module}")
        command: click.Command = getattr(module, entry.attribute)
        self._loaded[name] = command
        return command

    def __setitem__(self, name: str, command: click.Command) -> None:
        self._loaded[name] = command

    def __delitem__(self, name: str) -> None:
        found = name in self
        self._loaded.pop(name, None)
        self._table.pop(name, None)
        if not found:
            raise KeyError(name)

    def __contains__(self, name: object) -> bool:
        return name in self._loaded or name in self._table

    def __iter__(self) -> Iterator[str]:
        yield from self._table
        yield from (name for name in self._loaded if name not in self._table)

    def __len__(self) -> int:
        return len(self._table.keys() | self._loaded.keys())

    def listing(self, name: str) -> click.Command:
        """The command if it is loaded, else a stand-in with its summary as help (never imports)."""
        loaded = self._loaded.get(name)
        if loaded is not None:
            return loaded
        return click.Command(name, help=self._table[name].summary)


class LazyGroup(click.Group):
    """A click group over :class:`LazyCommands`: its help lists the commands without importing them."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self.commands = LazyCommands(COMMANDS)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        # click's own layout (three spaces between name and summary, the summary cut to the width),
        # with the stand-ins of commands not loaded: their short help is made from the same text.
        commands = self.commands
        assert isinstance(commands, LazyCommands)
        listed = [(name, commands.listing(name)) for name in self.list_commands(ctx)]
        listed = [(name, cmd) for name, cmd in listed if not cmd.hidden]
        if not listed:
            return
        limit = formatter.width - 6 - max(len(name) for name, _ in listed)
        with formatter.section("Commands"):
            formatter.write_dl([(name, cmd.get_short_help_str(limit)) for name, cmd in listed])


@click.group(
    cls=LazyGroup,
    context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100},
)
@click.version_option(__version__, prog_name="mtrr")
def main() -> None:
    """mtrr-kg: a knowledge-graph-first mission manager for cooperative autonomous vehicles."""
