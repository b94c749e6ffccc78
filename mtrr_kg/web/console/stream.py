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
from collections.abc import AsyncIterator
from typing import Any

from starlette.requests import Request
from starlette.responses import Response

from mtrr_kg.web.console.state import ConsoleState, Event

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


def _message(state: ConsoleState, event: Event) -> dict[str, Any]:
    return {"id": state.event_id(event.seq), "event": event.type, "data": event.data, "retry": RETRY_MS}


async def events(hub: Hub, last_id: str | None) -> AsyncIterator[dict[str, Any]]:
    """The messages of one client, from ``last_id`` on, until the client goes or the server stops."""
    state = hub.state
    hub._bind()
    snapshot, backlog = state.since(last_id)
    if snapshot is not None:
        cursor = int(snapshot["seq"])
        yield {
            "id": state.event_id(cursor),
            "event": "snapshot",
            "data": json.dumps(snapshot, separators=(",", ":"), default=str),
            "retry": RETRY_MS,
        }
    else:
        cursor = backlog[-1].seq if backlog else int((last_id or ":0").rpartition(":")[2])
        for event in backlog:
            yield _message(state, event)
    while not hub.closed:
        await hub.wait(cursor, PING_SECONDS)
        fresh = state.events_after(cursor)
        if fresh is None:  # the ring moved past this client: start it over from a snapshot
            snap = state.snapshot()
            cursor = int(snap["seq"])
            yield {
                "id": state.event_id(cursor),
                "event": "snapshot",
                "data": json.dumps(snap, separators=(",", ":"), default=str),
                "retry": RETRY_MS,
            }
            continue
        for event in fresh:
            yield _message(state, event)
            cursor = event.seq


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
