"""The audit of operator commands: who commanded what, when, and what the manager answered.

Every command — from the console (HTTP, operator = the name of the token presented) and from the MQTT
command channel (operator = the name in the command's topic when the channel knows one, else
``anonymous``) — is recorded twice:

- in the history, table ``operator_commands`` (revision 0005): the journal of record; a command is
  audited once this row is committed;
- in the graph (named graph ``https://w3id.org/mtrr/graph/operators``), with PROV-O: an
  ``mtrr:OperatorCommand`` (a ``prov:Activity``) ``prov:wasAssociatedWith`` the operator (a
  ``prov:Agent`` labelled with its name), ``prov:startedAtTime``, ``mtrr:commandName``,
  ``mtrr:commandVia``, ``mtrr:commandSucceeded``, ``mtrr:commandResult`` and ``prov:used`` the mission
  it named. A graph that refuses is retried with the next record (the history row is there already).

Arguments are summarized, never stored whole: an uploaded plan is recorded by its size, so the audit
does not grow with (or leak) the texts. Recording never raises into the command path: a failure is
logged, and the command's answer is unchanged.
"""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from rdflib import Literal, URIRef
from rdflib.namespace import PROV, RDF, RDFS, XSD
from sqlalchemy import BigInteger, Boolean, Column, Integer, MetaData, String, Table, select

from mtrr_kg import vocab
from mtrr_kg.errors import MtrrError
from mtrr_kg.operator import AuditHook
from mtrr_kg.protocol import OperatorCommand
from mtrr_kg.store.base import GraphStore
from mtrr_kg.store.history import History
from mtrr_kg.store.history.schema import ID_LEN, NAME_LEN, LongText, UtcDateTime

log = logging.getLogger(__name__)

#: The named graph of operators and their commands.
AUDIT_GRAPH = URIRef(vocab.GRAPH["operators"])
ANONYMOUS = "anonymous"
#: Longest text kept of one argument or of a result (the rest is cut, with its size said).
MAX_TEXT = 2000

# The table is this module's own (created by migration 0005), kept apart from the core history schema.
_metadata = MetaData()
operator_commands = Table(
    "operator_commands",
    _metadata,
    Column("id", BigInteger().with_variant(Integer(), "sqlite"), primary_key=True, autoincrement=True),
    Column("time", UtcDateTime, nullable=False),
    Column("operator", String(NAME_LEN), nullable=False),
    Column("via", String(16), nullable=False),
    Column("command", String(64), nullable=False),
    Column("mission_id", String(ID_LEN)),
    Column("vehicle", String(NAME_LEN)),
    Column("args", LongText, nullable=False),
    Column("ok", Boolean, nullable=False),
    Column("result", LongText, nullable=False),
)


@dataclass(frozen=True)
class CommandRecord:
    """One audited command, as stored."""

    id: int
    time: datetime
    operator: str
    via: str
    command: str
    mission: str | None
    vehicle: str | None
    args: Mapping[str, Any]
    ok: bool
    result: str

    def to_json(self) -> dict[str, Any]:
        return {
            "id": self.id,
            "time": self.time.isoformat().replace("+00:00", "Z"),
            "operator": self.operator,
            "via": self.via,
            "command": self.command,
            "mission": self.mission,
            "vehicle": self.vehicle,
            "args": dict(self.args),
            "ok": self.ok,
            "result": self.result,
        }


def summarize_args(args: Mapping[str, Any]) -> dict[str, Any]:
    """Arguments as recorded: short scalars as they are, long texts by their size."""
    out: dict[str, Any] = {}
    for key, value in args.items():
        if isinstance(value, str) and (len(value) > 200 or "\n" in value):
            out[key] = f"<{len(value.encode())} bytes>"
        elif isinstance(value, str | int | float | bool) or value is None:
            out[key] = value
        else:
            out[key] = _cut(json.dumps(value, default=str))
    return out


def _cut(text: str) -> str:
    return text if len(text) <= MAX_TEXT else text[:MAX_TEXT] + f"… ({len(text)} characters)"


def _bounded_name(value: str | None, limit: int) -> str | None:
    return None if value is None else value[:limit]


class AuditLog:
    """Records operator commands in the history and the graph (see the module docstring).

    ``listeners`` are called with each :class:`CommandRecord` once recorded (the console shows them).
    Thread-safe: commands arrive on the MQTT thread and on the HTTP server's worker threads.
    """

    def __init__(
        self,
        history: History,
        graph: GraphStore,
        *,
        clock: Callable[[], datetime] | None = None,
        mission_iri: Callable[[str], str | None] | None = None,
    ) -> None:
        self.history = history
        self.graph = graph
        #: The IRI of a mission id, when known (the graph's record links the command to it).
        self.mission_iri = mission_iri or (lambda mission_id: None)
        self._clock = clock or (lambda: datetime.now(UTC))
        self._lock = threading.Lock()
        self._graph_backlog: list[tuple[Any, Any, Any, Any]] = []
        self.listeners: list[Callable[[CommandRecord], None]] = []

    def record(
        self,
        operator: str | None,
        command: str,
        *,
        via: str,
        mission: str | None = None,
        vehicle: str | None = None,
        args: Mapping[str, Any] | None = None,
        ok: bool,
        result: str,
        mission_iri: str | None = None,
    ) -> CommandRecord | None:
        """Record one command and its outcome; returns the record, or None when the history refused
        it (logged: the command's answer to the operator does not change)."""
        who = (operator or ANONYMOUS)[:NAME_LEN]
        summary = summarize_args(args or {})
        now = self._clock()
        text = _cut(result)
        try:
            with self._lock, self.history.batch() as b:
                inserted = b.connection.execute(
                    operator_commands.insert().values(
                        time=now,
                        operator=who,
                        via=via[:16],
                        command=command[:64],
                        mission_id=_bounded_name(mission, ID_LEN),
                        vehicle=_bounded_name(vehicle, NAME_LEN),
                        args=json.dumps(summary, default=str),
                        ok=ok,
                        result=text,
                    )
                )
                key = inserted.inserted_primary_key
                assert key is not None  # an autoincrement insert always has one
                row_id = int(key[0])
        except MtrrError as exc:
            log.error("audit: command %s by %s not recorded: %s", command, who, exc)
            return None
        rec = CommandRecord(row_id, now, who, via, command, mission, vehicle, summary, ok, text)
        if mission_iri is None and mission is not None:
            try:
                mission_iri = self.mission_iri(mission)
            except Exception:  # a name is a nicety: the record stands without it
                log.exception("audit: no IRI for mission %r", mission)
        self._to_graph(rec, mission_iri)
        for listener in list(self.listeners):
            try:
                listener(rec)
            except Exception:
                log.exception("audit listener failed")
        return rec

    def _to_graph(self, rec: CommandRecord, mission_iri: str | None) -> None:
        node = vocab.data_iri("command", str(rec.id))
        agent = vocab.data_iri("operator", rec.operator)
        g = AUDIT_GRAPH
        quads = [
            (agent, RDF.type, PROV.Agent, g),
            (agent, RDFS.label, Literal(rec.operator), g),
            (node, RDF.type, vocab.OperatorCommand, g),
            (node, PROV.wasAssociatedWith, agent, g),
            (node, PROV.startedAtTime, Literal(rec.time.isoformat(), datatype=XSD.dateTime), g),
            (node, vocab.commandName, Literal(rec.command), g),
            (node, vocab.commandVia, Literal(rec.via), g),
            (node, vocab.commandSucceeded, Literal(rec.ok), g),
            (node, vocab.commandResult, Literal(rec.result), g),
        ]
        if mission_iri is not None:
            quads.append((node, PROV.used, URIRef(mission_iri), g))
        with self._lock:
            pending, self._graph_backlog = [*self._graph_backlog, *quads], []
            try:
                self.graph.add(pending)
            except MtrrError as exc:
                # The history row is the record; the graph gets it with the next command.
                self._graph_backlog = pending
                log.error("audit: graph refused command %s (kept for retry): %s", rec.id, exc)

    def commands(self, limit: int = 100) -> list[CommandRecord]:
        """The newest ``limit`` audited commands, oldest first."""
        t = operator_commands
        with self.history.batch() as b:
            rows = b.connection.execute(select(t).order_by(t.c.id.desc()).limit(limit)).mappings().all()
        return [
            CommandRecord(
                int(r["id"]),
                r["time"],
                r["operator"],
                r["via"],
                r["command"],
                r["mission_id"],
                r["vehicle"],
                json.loads(r["args"]),
                bool(r["ok"]),
                r["result"],
            )
            for r in reversed(rows)
        ]


def outcome_text(ok: bool, error: str | None, result: Mapping[str, Any]) -> str:
    """The manager's answer to a command, in words (what the audit and the console show)."""
    if not ok:
        return error or "refused"
    if isinstance(result.get("explanation"), str):
        return str(result["explanation"])
    if "mission" in result and "state" in result:
        return f"mission {result['mission']!r} is {result['state']}"
    return _cut(json.dumps(dict(result), default=str, sort_keys=True)) if result else "done"


def channel_hook(audit: AuditLog) -> AuditHook:
    """The :meth:`~mtrr_kg.operator.CommandChannel.audit` hook that records into ``audit``."""

    def hook(
        command: OperatorCommand,
        via: str,
        operator: str | None,
        ok: bool,
        error: str | None,
        result: Mapping[str, Any],
    ) -> None:
        mission = command.mission or (
            result.get("mission") if isinstance(result.get("mission"), str) else None
        )
        vehicle = command.args.get("vehicle")
        audit.record(
            operator,
            command.command,
            via=via,
            mission=mission,
            vehicle=vehicle if isinstance(vehicle, str) else None,
            args=command.args,
            ok=ok,
            result=outcome_text(ok, error, result),
        )

    return hook
