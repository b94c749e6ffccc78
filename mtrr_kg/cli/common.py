"""Shared CLI plumbing: error mapping, exit codes, shared options."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import click

from mtrr_kg import redaction
from mtrr_kg.errors import InputError, MtrrError

F = TypeVar("F", bound=Callable[..., Any])

#: Exit codes shared by every command (``mtrr validate`` documents them for plans).
EXIT_OK = 0
EXIT_FAILED = 1  # the input was read, and the answer is "no" (does not conform, refused)
EXIT_INPUT = 2  # the input could not be read


def fail(message: str, code: int = EXIT_FAILED) -> None:
    """Print ``message`` on stderr as ``mtrr: error: …`` (URL passwords masked) and exit with ``code``."""
    click.echo(f"mtrr: error: {redaction.text(message)}", err=True)
    sys.exit(code)


def handle_errors(func: F) -> F:
    """Turn library errors into one clear line on stderr and a documented exit code; never a traceback."""

    @functools.wraps(func)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return func(*args, **kwargs)
        except InputError as exc:
            fail(str(exc), EXIT_INPUT)
        except MtrrError as exc:
            fail(str(exc), EXIT_FAILED)
        return None

    return wrapper  # type: ignore[return-value]
