"""Options shared by several commands (decorators, as in sqlite-utils' ``output_options``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import click

F = TypeVar("F", bound=Callable[..., Any])


def broker_options(func: F) -> F:
    """``--broker URL`` (``MTRR_BROKER``) and ``--username`` (``MTRR_BROKER_USERNAME``); the password
    is read from ``MTRR_BROKER_PASSWORD`` only, never from the command line."""
    func = click.option(
        "--username",
        envvar="MTRR_BROKER_USERNAME",
        default=None,
        help="Broker user name [MTRR_BROKER_USERNAME].",
    )(func)
    func = click.option(
        "--broker",
        envvar="MTRR_BROKER",
        default="mqtt://127.0.0.1:1883",
        show_default=True,
        help="MQTT broker URL, mqtt://HOST:PORT or mqtts://HOST:PORT [MTRR_BROKER].",
    )(func)
    return func


def store_options(func: F) -> F:
    """``--data``, ``--graph``, ``--history`` (env ``MTRR_DATA``, ``MTRR_GRAPH``, ``MTRR_HISTORY``)."""
    func = click.option(
        "--history",
        "history_url",
        envvar="MTRR_HISTORY",
        default=None,
        help="History database URL (SQLAlchemy) [MTRR_HISTORY]; default: DATA/history.sqlite.",
    )(func)
    func = click.option(
        "--graph",
        "graph_url",
        envvar="MTRR_GRAPH",
        default=None,
        help="Graph store URL (oxigraph:PATH, memory:, oxigraph+http://…) [MTRR_GRAPH]; default: DATA/graph.",
    )(func)
    func = click.option(
        "--data",
        "data",
        envvar="MTRR_DATA",
        default=None,
        type=click.Path(file_okay=False),
        help="Data folder for the default stores [MTRR_DATA]; default: ./mtrr-data.",
    )(func)
    return func
