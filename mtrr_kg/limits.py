"""Input limits with safe defaults: message size, plan size and work, report rate per vehicle.

A message or plan over a limit is refused, the operator gets a ``limit_exceeded`` notification, and
nothing is written; the manager goes on. Defaults suit the trial fleet (a few vehicles at a few Hz) with
a wide margin; ``mtrr serve`` takes each as an option or an environment variable (``MTRR_MAX_*``).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from rdflib import Graph
from rdflib.term import Node

from mtrr_kg import protocol
from mtrr_kg import vocab as V
from mtrr_kg.errors import ConfigError, InputError

#: Largest vehicle report accepted (bytes of the MQTT payload); the protocol's own ceiling.
DEFAULT_MAX_MESSAGE_BYTES = protocol.MAX_MESSAGE_BYTES
#: Largest plan accepted by a start (bytes of Turtle text, plan and fleet together).
DEFAULT_MAX_PLAN_BYTES = 4 * 1024 * 1024
#: Most triples a plan (or fleet) may parse into; the parser stops there, which bounds its memory.
#: The trial's largest plan has about 700 triples; 2,000 actions make about 20,000.
DEFAULT_MAX_PLAN_TRIPLES = 50_000
#: Longest RDF list (rdf:first/rdf:rest chain) in a plan; the plan vocabulary needs none longer than
#: an ontology's enumeration, so a long list is an attack on the validator's time and memory.
DEFAULT_MAX_LIST_ITEMS = 1_000
#: Most actions (mtrr:hasAction) in one plan; a start at this size is checked in a few seconds.
DEFAULT_MAX_PLAN_ACTIONS = 2_000
#: Reports per second per vehicle (all kinds together), sustained; 0 = no limit.
DEFAULT_MAX_REPORT_RATE = 500.0
#: Reports a vehicle may send at once above the sustained rate (the bucket's size).
DEFAULT_REPORT_BURST = 1000


@dataclass(frozen=True)
class Limits:
    """The manager's input limits. ``max_report_rate`` 0 turns rate limiting off."""

    max_message_bytes: int = DEFAULT_MAX_MESSAGE_BYTES
    max_plan_bytes: int = DEFAULT_MAX_PLAN_BYTES
    max_report_rate: float = DEFAULT_MAX_REPORT_RATE
    report_burst: int = DEFAULT_REPORT_BURST
    max_plan_triples: int = DEFAULT_MAX_PLAN_TRIPLES
    max_list_items: int = DEFAULT_MAX_LIST_ITEMS
    max_plan_actions: int = DEFAULT_MAX_PLAN_ACTIONS

    def __post_init__(self) -> None:
        for name in ("max_plan_triples", "max_list_items", "max_plan_actions"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"{name.replace('_', ' ')} {getattr(self, name)}: must be > 0")
        if not 0 < self.max_message_bytes <= protocol.MAX_COMMAND_BYTES:
            raise ConfigError(
                f"max message size {self.max_message_bytes}: must be within 1..{protocol.MAX_COMMAND_BYTES}"
            )
        if self.max_plan_bytes <= 0:
            raise ConfigError(f"max plan size {self.max_plan_bytes}: must be > 0")
        if self.max_report_rate < 0 or self.report_burst < 1:
            raise ConfigError(
                f"report rate {self.max_report_rate}/s, burst {self.report_burst}: need rate >= 0, burst >= 1"
            )

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None, **overrides: float | int | None) -> Limits:
        """Limits from ``MTRR_MAX_MESSAGE_BYTES``, ``MTRR_MAX_PLAN_BYTES``, ``MTRR_MAX_REPORT_RATE``,
        ``MTRR_REPORT_BURST``, ``MTRR_MAX_PLAN_TRIPLES``, ``MTRR_MAX_LIST_ITEMS``,
        ``MTRR_MAX_PLAN_ACTIONS``; ``overrides`` that are not None win. ConfigError on a bad value."""
        env = os.environ if env is None else env
        values: dict[str, float | int] = {}
        for name, kind in (
            ("max_message_bytes", int),
            ("max_plan_bytes", int),
            ("max_report_rate", float),
            ("report_burst", int),
            ("max_plan_triples", int),
            ("max_list_items", int),
            ("max_plan_actions", int),
        ):
            var = f"MTRR_{name.upper()}"
            given = overrides.get(name)
            if given is not None:
                values[name] = given
            elif var in env:
                try:
                    values[name] = kind(env[var])
                except ValueError:
                    raise ConfigError(f"{var}={env[var]!r}: expected a number") from None
        return cls(**values)  # type: ignore[arg-type]


class LimitExceeded(InputError):
    """An input over one of the :class:`Limits`; ``limit`` names it (``max_plan_triples``…)."""

    def __init__(self, message: str, limit: str, *, hint: str | None = None) -> None:
        super().__init__(message, hint=hint)
        self.limit = limit


def check_plan_work(graph: Graph, label: str, limits: Limits) -> None:
    """Refuse a parsed plan (or fleet, or an edit's actions) whose validation would be too much work:
    more actions than ``max_plan_actions`` or an RDF list longer than ``max_list_items``. The triple
    count is bounded earlier, while parsing (:func:`mtrr_kg.plan.read_rdf`). Linear in the graph's
    size.

    Raises:
        LimitExceeded: naming ``label``, the limit and the size found.
    """
    # Actions linked from a plan, and typed actions (an edit's inserted actions have no plan node)
    actions = len(
        set(graph.objects(None, V.hasAction))
        | set(graph.subjects(V.RDF.type, V.HighLevelAction))
        | set(graph.subjects(V.RDF.type, V.LowLevelAction))
    )
    if actions > limits.max_plan_actions:
        raise LimitExceeded(
            f"{label}: {actions} actions, over the limit of {limits.max_plan_actions} per plan",
            "max_plan_actions",
            hint="split the mission, or raise --max-plan-actions (MTRR_MAX_PLAN_ACTIONS)",
        )
    longest = _longest_list(graph)
    if longest > limits.max_list_items:
        raise LimitExceeded(
            f"{label}: an RDF list of {longest} items, over the limit of {limits.max_list_items}",
            "max_list_items",
            hint="a plan needs no long lists; raise --max-list-items (MTRR_MAX_LIST_ITEMS) if intended",
        )


def _longest_list(graph: Graph) -> int:
    """Items in the longest rdf:rest chain (a cycle counts each node once)."""
    rest: dict[Node, Node] = {}
    for s, _, o in graph.triples((None, V.RDF.rest, None)):
        rest[s] = o  # a node with two rdf:rest is malformed anyway; one of them is enough to measure
    length: dict[Node, int] = {}
    for start in rest:
        path: list[Node] = []
        on_path: set[Node] = set()
        node: Node | None = start
        while node is not None and node in rest and node not in length and node not in on_path:
            path.append(node)
            on_path.add(node)
            node = rest[node]
        tail = length.get(node, 0) if node is not None else 0
        for item in reversed(path):
            tail += 1
            length[item] = tail
    return max(length.values(), default=0)


#: Buckets a RateLimiter keeps before it forgets the full ones (a full bucket is no bucket at all).
MAX_BUCKETS = 10_000


class RateLimiter:
    """A token bucket per vehicle: ``rate`` tokens per second, at most ``burst`` saved. Thread-safe.

    Memory is bounded: past :data:`MAX_BUCKETS` vehicles, the buckets that have refilled are dropped
    (a vehicle seen again starts full, which it would be anyway)."""

    def __init__(self, rate: float, burst: int, clock: Callable[[], float] = time.monotonic) -> None:
        self.rate = rate
        self.burst = burst
        self.clock = clock
        self._buckets: dict[str, tuple[float, float]] = {}  # vehicle → (tokens, at)
        self._lock = threading.Lock()

    def allow(self, vehicle: str) -> bool:
        """Take one token for ``vehicle``; False when its bucket is empty (over the rate)."""
        if self.rate <= 0:
            return True
        now = self.clock()
        with self._lock:
            if vehicle not in self._buckets and len(self._buckets) >= MAX_BUCKETS:
                self._forget_full(now)
            tokens, at = self._buckets.get(vehicle, (float(self.burst), now))
            tokens = min(float(self.burst), tokens + (now - at) * self.rate)
            if tokens < 1.0:
                self._buckets[vehicle] = (tokens, now)
                return False
            self._buckets[vehicle] = (tokens - 1.0, now)
            return True

    def _forget_full(self, now: float) -> None:
        buckets = self._buckets
        full = [v for v, (tokens, at) in buckets.items() if tokens + (now - at) * self.rate >= self.burst]
        for v in full:
            del self._buckets[v]
        if len(self._buckets) >= MAX_BUCKETS:  # every one busy: forget the oldest half
            for v in sorted(self._buckets, key=lambda v: self._buckets[v][1])[: MAX_BUCKETS // 2]:
                del self._buckets[v]
