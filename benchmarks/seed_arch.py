"""The seed's storage architecture rebuilt, for side-by-side ratios: per report one committed INSERT into
SQLite (WAL, synchronous=FULL) and one SPARQL UPDATE (``INSERT DATA``, HTTP keep-alive) to a graph
server; a state vector with salinity costs the seed a second ontology call, so it gets a second UPDATE.

Each part is timed on its own, so the relational share of the ontology's time comes out as in the paper.
"""

from __future__ import annotations

import dataclasses
import sqlite3
import time
from dataclasses import dataclass
from pathlib import Path

import httpx

from mtrr_kg import vocab
from mtrr_kg.model import StateVector, TaskStatusReport
from mtrr_kg.store import rdfmap

FLEET_NS = "https://example.org/trondheim/fleet/"


@dataclass
class SeedTimes:
    """Milliseconds summed per part, and how many reports of each kind."""

    sv_db_ms: float = 0.0
    sv_graph_ms: float = 0.0
    salinity_ms: float = 0.0
    status_db_ms: float = 0.0
    status_graph_ms: float = 0.0
    vectors: int = 0
    salinity: int = 0
    statuses: int = 0


class SeedArchitecture:
    """Stores reports the seed's way; ``close()`` releases the database and the HTTP client."""

    def __init__(self, server_http: str, folder: Path) -> None:
        self.http = server_http
        self.db = sqlite3.connect(folder / "seed.sqlite", isolation_level=None)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=FULL")
        self.db.execute(
            "CREATE TABLE sv (vehicle TEXT, msg_id TEXT, time TEXT, lat REAL, lon REAL, depth REAL,"
            " altitude REAL, speed REAL, heading REAL, salinity REAL, UNIQUE(vehicle, msg_id))"
        )
        self.db.execute(
            "CREATE TABLE status (vehicle TEXT, msg_id TEXT, mission TEXT, task TEXT, status TEXT,"
            " time TEXT, UNIQUE(vehicle, msg_id))"
        )
        self.client = httpx.Client(timeout=30.0)
        self.times = SeedTimes()

    def close(self) -> None:
        self.client.close()
        self.db.close()

    def _update(self, text: str) -> float:
        t0 = time.perf_counter()
        self.client.post(f"{self.http}/update", data={"update": text}).raise_for_status()
        return (time.perf_counter() - t0) * 1000.0

    def _commit(self, sql: str, row: tuple[object, ...]) -> float:
        t0 = time.perf_counter()
        self.db.execute("BEGIN")
        self.db.execute(sql, row)
        self.db.execute("COMMIT")
        return (time.perf_counter() - t0) * 1000.0

    def state_vector(self, v: StateVector, mission_id: str) -> None:
        t = self.times
        t.sv_db_ms += self._commit(
            "INSERT INTO sv VALUES (?,?,?,?,?,?,?,?,?,?)",
            (v.vehicle, v.msg_id, v.time.isoformat(), v.lat, v.lon, v.depth, v.altitude, v.speed,
             v.heading, v.salinity),
        )  # fmt: skip
        graph = vocab.mission_graph(mission_id)
        g = rdfmap.iri(graph)
        mission = str(vocab.data_iri("mission", mission_id))
        plain = v if v.salinity is None else dataclasses.replace(v, salinity=None)
        triples = rdfmap.state_vector_nquads(plain, FLEET_NS + v.vehicle, mission, graph)
        triples = triples.replace(f" {g} .\n", " .\n")
        t.sv_graph_ms += self._update(f"INSERT DATA {{ GRAPH {g} {{\n{triples}}} }}")
        t.vectors += 1
        if v.salinity is not None:
            node = rdfmap.iri(rdfmap.report_node("sv", v.vehicle, v.msg_id))
            sal = f"<{vocab.MTRR_NS}salinity>"
            lit = f'"{v.salinity}"^^<http://www.w3.org/2001/XMLSchema#double>'
            t.salinity_ms += self._update(f"INSERT DATA {{ GRAPH {g} {{ {node} {sal} {lit} }} }}")
            t.salinity += 1

    def status(self, r: TaskStatusReport) -> None:
        t = self.times
        t.status_db_ms += self._commit(
            "INSERT INTO status VALUES (?,?,?,?,?,?)",
            (r.vehicle, r.msg_id, r.mission, r.task, r.status.value, r.time.isoformat()),
        )
        graph = vocab.mission_graph(r.mission)
        g = rdfmap.iri(graph)
        mission = str(vocab.data_iri("mission", r.mission))
        triples = rdfmap.status_nquads(r, FLEET_NS + r.vehicle, mission, graph).replace(f" {g} .\n", " .\n")
        t.status_graph_ms += self._update(f"INSERT DATA {{ GRAPH {g} {{\n{triples}}} }}")
        t.statuses += 1
