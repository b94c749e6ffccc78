"""`mtrr` imports what a command needs when it runs (issue 20 item 5).

`mtrr --help` lists the commands from the table in `mtrr_kg.cli` alone; these tests hold that table
to the command modules, and check in fresh processes which modules a command loads (behaviour, not
timing: the timings are in benchmarks/bench_cli.py)."""

from __future__ import annotations

import importlib
import json
import pkgutil
import subprocess
import sys

import click
import pytest

import mtrr_kg.cli
from mtrr_kg.cli import COMMANDS, LazyCommands, LazyGroup, main
from tests.conftest import EXAMPLES, REPO, free_port

#: Libraries no command needs to print the top-level help (each costs tens of milliseconds or more).
HEAVY = (
    "rdflib",
    "pyshacl",
    "pyoxigraph",
    "owlrl",
    "reasonable",
    "shapely",
    "numpy",
    "sqlalchemy",
    "alembic",
    "paho",
    "jsonschema",
    "httpx",
    "starlette",
    "sse_starlette",
    "uvicorn",
    "matplotlib",
    "pymavlink",
    "rich",
)

_PROBE = """
import json, sys
from mtrr_kg.cli import main
try:
    main(sys.argv[1:], prog_name="mtrr")
except SystemExit:
    pass
print(json.dumps(sorted(sys.modules)), file=sys.stderr)
"""


def loaded_by(*args: str) -> tuple[set[str], str]:
    """The top-level and ``mtrr_kg`` modules loaded by ``mtrr ARGS`` in a fresh process, and its stdout."""
    done = subprocess.run(
        [sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, cwd=REPO, timeout=120
    )
    modules = json.loads(done.stderr.strip().splitlines()[-1])
    return {m if m.startswith("mtrr_kg") else m.split(".")[0] for m in modules}, done.stdout


def _defined_commands() -> dict[str, tuple[str, str]]:
    """Every click command defined at the top level of a module of mtrr_kg.cli: name → (module, attribute)."""
    found: dict[str, tuple[str, str]] = {}
    for info in pkgutil.iter_modules(mtrr_kg.cli.__path__):
        module = importlib.import_module(f"mtrr_kg.cli.{info.name}")
        for attribute in ("command", "import_command", "export_command"):
            cmd = getattr(module, attribute, None)
            if isinstance(cmd, click.Command) and cmd.name:
                found[cmd.name] = (info.name, attribute)
        for cmd in getattr(module, "commands", ()):
            assert cmd.name in found, f"mtrr_kg.cli.{info.name}.commands holds {cmd.name}, not found"
    return found


def test_the_table_names_every_command_where_it_lives() -> None:
    assert {name: (e.module, e.attribute) for name, e in COMMANDS.items()} == _defined_commands()


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_each_summary_is_its_commands_own_help(name: str) -> None:
    """The help listing, made from the table, says what each command's own help would say."""
    real = main.commands[name]
    assert real.name == name
    stand_in = click.Command(name, help=COMMANDS[name].summary)
    for limit in (20, 45, 60, 80, 120, 400):
        assert stand_in.get_short_help_str(limit) == real.get_short_help_str(limit), limit


def test_help_imports_no_command_module_and_no_heavy_library() -> None:
    modules, out = loaded_by("--help")
    assert "validate  Validate a mission PLAN" in out
    assert sorted(modules & set(HEAVY)) == []
    assert sorted(m for m in modules if m.startswith("mtrr_kg.")) == ["mtrr_kg.cli"]


def test_help_lists_the_same_lines_as_the_loaded_commands() -> None:
    """A group with no module loaded yet prints the same help as one built of the loaded commands
    (as `mtrr` was before the table)."""
    fresh = LazyGroup("mtrr", help=main.help, params=main.params, context_settings=main.context_settings)
    assert isinstance(fresh.commands, LazyCommands)
    assert all(fresh.commands.listing(name) is not main.commands[name] for name in COMMANDS)
    lazy = fresh.get_help(click.Context(fresh, info_name="mtrr", terminal_width=80))
    loaded = click.Group(
        "mtrr",
        commands=[main.commands[name] for name in COMMANDS],
        help=main.help,
        params=main.params,
        context_settings=main.context_settings,
    )
    assert lazy == loaded.get_help(click.Context(loaded, info_name="mtrr", terminal_width=80))
    assert "Commands:" in lazy


def test_validate_loads_neither_the_history_nor_mqtt_nor_the_web() -> None:
    modules, out = loaded_by(
        "validate", str(EXAMPLES / "plan-fig4.ttl"), "--fleet", str(EXAMPLES / "fleet.ttl")
    )
    assert out.strip() == "conforms: yes"
    unneeded = {"sqlalchemy", "alembic", "paho", "httpx", "starlette", "uvicorn", "matplotlib", "pymavlink"}
    assert sorted(modules & (unneeded | {"owlrl", "reasonable"})) == []
    assert (
        sorted(m for m in modules if m.startswith(("mtrr_kg.store", "mtrr_kg.manager", "mtrr_kg.web"))) == []
    )


def test_lazy_commands_is_a_mapping_that_imports_on_access() -> None:
    table = {"validate": COMMANDS["validate"], "kg": COMMANDS["kg"]}
    commands = LazyCommands(table)
    assert list(commands) == ["validate", "kg"] and len(commands) == 2
    assert "kg" in commands and "serve" not in commands
    assert commands.listing("kg").help == COMMANDS["kg"].summary  # a stand-in: nothing imported yet
    assert commands["kg"] is importlib.import_module("mtrr_kg.cli.kg").command
    assert commands.listing("kg") is commands["kg"]
    extra = click.Command("extra")
    commands["extra"] = extra
    assert list(commands) == ["validate", "kg", "extra"] and commands["extra"] is extra
    del commands["validate"]
    assert "validate" not in commands and len(commands) == 2
    with pytest.raises(KeyError):
        commands["serve"]
    with pytest.raises(KeyError):
        del commands["serve"]


def test_an_unknown_command_is_a_usage_error() -> None:
    done = subprocess.run(
        [sys.executable, "-m", "mtrr_kg", "valdate"], capture_output=True, text=True, cwd=REPO, timeout=120
    )
    assert done.returncode == 2
    assert "No such command 'valdate'" in done.stderr


def test_an_operator_command_loads_neither_the_manager_nor_rdf() -> None:
    """`mtrr mission status` is a client of a running manager: the broker and the wire protocol only
    (here the broker is not there: the command fails to connect, after its imports)."""
    modules, _ = loaded_by(
        "mission", "status", "--broker", f"mqtt://127.0.0.1:{free_port()}", "--timeout", "1"
    )
    assert {"paho", "mtrr_kg.transport.mqtt"} <= modules  # it did try the broker
    assert sorted(modules & {"rdflib", "pyshacl", "sqlalchemy", "alembic", "shapely", "starlette"}) == []
    ours = ("mtrr_kg.manager", "mtrr_kg.store", "mtrr_kg.interchange", "mtrr_kg.validation", "mtrr_kg.web")
    assert sorted(m for m in modules if m.startswith(ours)) == []


@pytest.mark.parametrize(
    "name", ["mission", "fleet", "watch", "events", "report", "console", "bridge", "demo"]
)
def test_a_commands_help_loads_no_store_and_no_manager(name: str) -> None:
    modules, out = loaded_by(name, "--help")
    assert f"Usage: mtrr {name}" in out
    assert (
        sorted(modules & {"sqlalchemy", "alembic", "starlette", "uvicorn", "matplotlib", "pymavlink"}) == []
    )
    assert (
        sorted(m for m in modules if m.startswith(("mtrr_kg.manager", "mtrr_kg.store", "mtrr_kg.station")))
        == []
    )
