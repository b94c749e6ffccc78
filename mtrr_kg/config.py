"""Where the stores and the broker are: options, ``MTRR_*`` environment variables, defaults.

Defaults put everything in one local data folder (``./mtrr-data``): an embedded Oxigraph store in
``graph/`` and a SQLite history in ``history.sqlite``. Secrets (broker passwords) come only from the
environment.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

DEFAULT_DATA_DIR = Path("mtrr-data")


def data_dir(value: str | os.PathLike[str] | None = None) -> Path:
    """The data folder: ``value``, else ``$MTRR_DATA``, else ``./mtrr-data``."""
    return Path(value or os.environ.get("MTRR_DATA") or DEFAULT_DATA_DIR)


def graph_url(value: str | None = None, data: Path | None = None) -> str:
    """Graph store URL: ``value``, else ``$MTRR_GRAPH``, else ``oxigraph:<data>/graph``."""
    return value or os.environ.get("MTRR_GRAPH") or f"oxigraph:{(data or data_dir()) / 'graph'}"


def history_url(value: str | None = None, data: Path | None = None) -> str:
    """History database URL (SQLAlchemy): ``value``, else ``$MTRR_HISTORY``, else a SQLite file."""
    return value or os.environ.get("MTRR_HISTORY") or f"sqlite:///{(data or data_dir()) / 'history.sqlite'}"


@dataclass(frozen=True)
class BrokerSettings:
    """MQTT connection settings; the password is read from ``$MTRR_BROKER_PASSWORD`` only."""

    url: str = "mqtt://127.0.0.1:1883"
    username: str | None = None
    password: str | None = None
    ca_file: str | None = None
    client_id: str | None = None

    @classmethod
    def from_env(cls, url: str | None = None, username: str | None = None) -> BrokerSettings:
        return cls(
            url=url or os.environ.get("MTRR_BROKER", cls.url),
            username=username or os.environ.get("MTRR_BROKER_USERNAME"),
            password=os.environ.get("MTRR_BROKER_PASSWORD"),
            ca_file=os.environ.get("MTRR_BROKER_CA"),
        )
