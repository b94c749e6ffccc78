"""Shared CLI plumbing: error mapping, exit codes, shared options.

Every command follows one table of exit codes (docs/cli.md):

* ``0`` done: the plan conforms, the mission started, the query answered (ASK true);
* ``1`` refused or failed: the input was read and the answer is "no" (does not conform, refused,
  ASK false), or a store, the broker or the manager failed while the command ran;
* ``2`` the command could not start: an unreadable or malformed input (file, option value, URL,
  query parameter), an unknown name (query, parameter, mission, vehicle, format), or a store that
  does not exist. Click's own usage errors are 2 as well.
"""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NoReturn, TypeVar

import click

from mtrr_kg import redaction
from mtrr_kg.errors import ConfigError, InputError, MtrrError, UnknownName

if TYPE_CHECKING:  # only for annotations: the wire protocol (its JSON Schemas) loads when a command needs it
    from mtrr_kg.protocol import Reply

F = TypeVar("F", bound=Callable[..., Any])

EXIT_OK = 0
EXIT_FAILED = 1  # the input was read, and the answer is "no" (does not conform, refused), or a failure
EXIT_INPUT = 2  # the input could not be read, a name is unknown, a store is missing

#: Error kind an operator reply carries in ``result["error_kind"]`` when the manager did not know a
#: name (mission, vehicle) or could not read the command: the CLI exits 2 for these, as for local input.
REPLY_INPUT_KINDS = frozenset({"unknown_name", "bad_input"})


def exit_code(exc: MtrrError) -> int:
    """The exit code of a library error: 2 for input, configuration and unknown names, else 1."""
    return EXIT_INPUT if isinstance(exc, InputError | ConfigError | UnknownName) else EXIT_FAILED


def reply_exit_code(reply: Reply) -> int:
    """The exit code of an error reply from the manager: 2 for an unknown name or unreadable
    command input (its ``error_kind``), 1 for a refusal."""
    return EXIT_INPUT if reply.result.get("error_kind") in REPLY_INPUT_KINDS else EXIT_FAILED


def fail(message: str, code: int = EXIT_FAILED) -> NoReturn:
    """Print ``message`` on stderr as ``mtrr: error: …`` (URL passwords masked) and exit with ``code``."""
    click.echo(f"mtrr: error: {redaction.text(message)}", err=True)
    sys.exit(code)


def handle_errors(func: F) -> F:
    """Turn library errors into one clear line on stderr and a documented exit code; never a traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except MtrrError as exc:
            fail(str(exc), exit_code(exc))

    return wrapper  # type: ignore[return-value]
