"""One exception root, grouped subclasses.

Lower-layer errors (rdflib parser errors, SQLAlchemy, pyoxigraph, httpx, paho) are mapped to these at
the module boundary that calls the library, so users catch our names, never a driver's. Each error's
message says *where* (file, node, field, topic) and *what* is wrong; ``hint`` optionally says what to do.
"""

from __future__ import annotations


class MtrrError(Exception):
    """Root of every error mtrr-kg raises on purpose."""

    def __init__(self, message: str, *, hint: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.hint = hint

    def __str__(self) -> str:
        return self.message if self.hint is None else f"{self.message}\n  hint: {self.hint}"


# --- Input: files, plans, messages ---
class InputError(MtrrError):
    """Input that could not be read or understood (exit code 2 at the CLI)."""


class UnknownName(MtrrError):
    """A name the user gave (query, parameter, mission, vehicle, format) that names nothing known
    (exit code 2 at the CLI, like unreadable input). A mixin: the concrete errors below also keep
    their family (a :class:`QueryError`, a :class:`MissionError`) for the library's callers."""


class RdfSyntaxError(InputError):
    """An RDF file or text that does not parse (names the source and, when known, the line)."""


class PlanError(InputError):
    """A plan graph that cannot be turned into a mission (missing mission node, several missions…)."""


class MessageError(InputError):
    """A wire message (JSON) that is malformed or breaks its schema; names the topic and the field."""


class ValidationFailed(MtrrError):
    """A plan or fleet that does not conform; ``report`` holds the explained validation report."""

    def __init__(self, message: str, report: object, *, hint: str | None = None) -> None:
        super().__init__(message, hint=hint)
        self.report = report


# --- Stores ---
class StoreError(MtrrError):
    """A graph or history store failed."""


class StoreUnavailable(StoreError):
    """The store cannot be reached now; the operation may be retried later."""


class QueryError(StoreError):
    """A SPARQL query or update that is malformed, refused (read-only), or lacks a parameter."""


class UnknownTerm(QueryError, UnknownName):
    """A query parameter written as a name (codename, mission id, local name) that names no vehicle,
    mission or action in the store, or several (mtrr_kg/resolve.py)."""


class UnknownQuery(QueryError, UnknownName):
    """No named query by that name, or a parameter the query does not declare."""


class QueryParameterError(QueryError, InputError):
    """A query parameter value that cannot be read as the type the query declares."""


class MissingStore(StoreError, InputError):
    """A reading command named a store that does not exist (a typo): nothing was created."""


class HistoryError(StoreError):
    """The relational history failed (schema, connection, constraint)."""


class HistoryRefused(HistoryError):
    """The history refuses this input (over a column's length, not an IRI, a broken constraint):
    trying it again would fail again, so a report refused so is refused for good (not retried)."""


# --- Mission logic ---
class MissionError(MtrrError):
    """A mission activity that was refused (explained in the message)."""


class MissionRefused(MissionError):
    """A start refused by a precondition: id in use, vehicle busy, vehicle unavailable…"""


class UnknownMission(MissionError, UnknownName):
    """No mission with that id."""


class UnknownVehicle(MissionError, UnknownName):
    """No vehicle with that codename (in the registry, or in the mission named)."""


class ReportRefused(MissionError):
    """A report for an unknown mission, vehicle or task, or a spoofed sender."""


# --- Transport ---
class TransportError(MtrrError):
    """The bus to vehicles and operator failed."""


class ConfigError(MtrrError):
    """A bad store URL, option or environment variable."""
