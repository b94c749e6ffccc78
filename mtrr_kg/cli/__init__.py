"""The ``mtrr`` command: a thin layer over the library.

Each sub-module defines one command or group and registers it on :data:`main`. Commands parse
options, call one library function and render its result; errors are turned into clear messages and
documented exit codes by :func:`mtrr_kg.cli.common.handle_errors`.
"""

from __future__ import annotations

import importlib
import importlib.util

import click

from mtrr_kg import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"], "max_content_width": 100})
@click.version_option(__version__, prog_name="mtrr")
def main() -> None:
    """mtrr-kg: a knowledge-graph-first mission manager for cooperative autonomous vehicles."""


# Command modules, in help order. Each has a top-level ``command`` (a click command or group), or
# ``commands``, a tuple of them.
_COMMAND_MODULES = (
    "validate",
    "mission",
    "fleet",
    "query",
    "kg",
    "events",
    "watch",
    "report",
    "serve",
    "console",
    "sim",
    "bridge",
    "demo",
    "interchange",
)

for _name in _COMMAND_MODULES:
    _module_name = f"mtrr_kg.cli.{_name}"
    if importlib.util.find_spec(_module_name) is not None:
        _module = importlib.import_module(_module_name)
        for _command in getattr(_module, "commands", None) or (_module.command,):
            main.add_command(_command)
