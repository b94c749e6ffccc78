"""The console's browser helpers of :mod:`mtrr_kg.testing.browser`, with a missing Chromium turned
into :func:`tests.conftest.unavailable` (skip locally, fail in CI)."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from mtrr_kg.testing import browser as _browser
from mtrr_kg.testing.browser import (
    CHROME_FLAGS,
    MTRR,
    ServeProcess,
    SimProcess,
    console_stats,
    env,
    login,
    marker_positions,
    outside_loopback,
    requested_urls,
    write_tokens,
)
from mtrr_kg.testing.waiting import wait_for
from tests.conftest import unavailable

__all__ = [
    "CHROME_FLAGS",
    "MTRR",
    "ServeProcess",
    "SimProcess",
    "chrome",
    "chrome_paths",
    "console_stats",
    "env",
    "login",
    "marker_positions",
    "outside_loopback",
    "requested_urls",
    "wait_for",
    "write_tokens",
]


def chrome_paths() -> tuple[str, str]:
    """Debian's chromium and chromium-driver; unavailable() when either is missing."""
    paths = _browser.chrome_paths()
    if paths is None:
        unavailable("chromium and chromium-driver (Debian packages) are not installed")
    return paths


@contextmanager
def chrome() -> Iterator[Any]:
    """A headless Chromium (see :func:`mtrr_kg.testing.browser.chrome`); unavailable() without one."""
    chrome_paths()
    with _browser.chrome() as web:
        yield web
