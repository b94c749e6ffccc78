"""The push stream: Server-Sent Events (sse-starlette) from the console state to every open page.

Each event has the id ``EPOCH:SEQ`` (see :mod:`mtrr_kg.web.console.state`), its type as the SSE event
name and its JSON as data. A client that connects (or reconnects: browsers send ``Last-Event-ID`` by
themselves) with an id of this run still in the ring gets the events after it, then the live ones;
any other client gets a ``snapshot`` first. A client that falls so far behind that the ring has moved
past it while it was being served also gets a snapshot, so no client ever skips an event silently.

:class:`Hub` moves "there are new events" from the manager's threads to the server's event loop: one
``call_soon_threadsafe`` per burst of events, never per client.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
from collections.abc import AsyncGenerator
from typing import Any

from starlette.requests import Request
from starlette.responses import Response

from mtrr_kg.web.console.state import ConsoleState

#: Milliseconds a browser waits before reconnecting (the SSE ``retry`` field).
RETRY_MS = 1000
#: Seconds between keep-alive comments (proxies drop idle connections).
PING_SECONDS = 15


class Hub:
    """Wakes the streams of one event loop when the state has new events."""

    def __init__(self, state: ConsoleState) -> None:
        self.state = state
        self._loop: asyncio.AbstractEventLoop | None = None
        self._changed: asyncio.Event | None = None
        self._scheduled = False
        self._lock = threading.Lock()
        self.closed = False
        state.listen(self._from_any_thread)

    def _bind(self) -> asyncio.Event:
        if self._changed is None:
            self._loop = asyncio.get_running_loop()
            self._changed = asyncio.Event()
        return self._changed

    def _from_any_thread(self) -> None:
        loop = self._loop
        if loop is None:
            return  # no stream yet: a first client starts from a snapshot anyway
        with self._lock:
            if self._scheduled:
                return
            self._scheduled = True
        with contextlib.suppress(RuntimeError):  # the loop is closed: the server stopped
            loop.call_soon_threadsafe(self._wake)

    def _wake(self) -> None:
        with self._lock:
            self._scheduled = False
        changed, self._changed = self._changed, asyncio.Event()
        if changed is not None:
            changed.set()

    async def wait(self, seq: int, timeout: float) -> None:
        """Return once the state has an event after ``seq`` (or after ``timeout`` seconds)."""
        changed = self._bind()
        if self.state.seq > seq:
            return
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(changed.wait(), timeout)

    def close(self) -> None:
        self.closed = True


def _snapshot_message(state: ConsoleState, snapshot: dict[str, Any], first: bool) -> bytes:
    text = json.dumps(snapshot, separators=(",", ":"), default=str)
    retry = f"retry: {RETRY_MS}\n" if first else ""
    return f"{retry}id: {state.event_id(int(snapshot['seq']))}\nevent: snapshot\ndata: {text}\n\n".encode()


async def events(hub: Hub, last_id: str | None) -> AsyncGenerator[bytes]:
    """The SSE messages of one client, from ``last_id`` on, until the client goes or the server stops.

    Each yield is one write: every event pending for this client at once (encoded once for all
    clients, see :class:`~mtrr_kg.web.console.state.Event`), so a burst costs one send, not one each.
    """
    state = hub.state
    hub._bind()
    snapshot, backlog = state.since(last_id)
    if snapshot is not None:
        cursor = int(snapshot["seq"])
        yield _snapshot_message(state, snapshot, True)
    else:
        cursor = backlog[-1].seq if backlog else int((last_id or ":0").rpartition(":")[2])
        yield f"retry: {RETRY_MS}\n\n".encode() + b"".join(e.wire for e in backlog)
    while not hub.closed:
        await hub.wait(cursor, PING_SECONDS)
        fresh = state.events_after(cursor)
        if fresh is None:  # the ring moved past this client: start it over from a snapshot
            snap = state.snapshot()
            cursor = int(snap["seq"])
            yield _snapshot_message(state, snap, False)
            continue
        if fresh:
            cursor = fresh[-1].seq
            yield b"".join(e.wire for e in fresh)


def response(hub: Hub, request: Request) -> Response:
    """The ``text/event-stream`` response for ``request`` (``Last-Event-ID`` header, or the
    ``last`` query parameter for a client that cannot set headers)."""
    from sse_starlette.sse import EventSourceResponse

    last = request.headers.get("last-event-id") or request.query_params.get("last")
    return EventSourceResponse(
        events(hub, last),
        ping=PING_SECONDS,
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )
