"""The HTTP server of ``mtrr serve``: a Starlette application on uvicorn, in a thread of the manager.

The socket is bound in the caller's thread (a port in use is a clear error at start, and ``PORT`` 0
gives a free port whose number is known at once); the server then runs in a daemon thread until
:meth:`WebServer.stop`. The address actually bound is written to ``DATA/http.url`` so that commands on
the same machine (``mtrr console``, ``mtrr query``) find the running manager.
"""

from __future__ import annotations

import contextlib
import importlib
import importlib.util
import logging
import socket
import sys
import threading
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mtrr_kg.errors import InputError, MtrrError
from mtrr_kg.web.access import OperatorTokens, is_loopback

if TYPE_CHECKING:
    from starlette.applications import Starlette
    from starlette.routing import BaseRoute

    from mtrr_kg.station import Station

log = logging.getLogger(__name__)

DEFAULT_HTTP = "127.0.0.1:8080"
URL_FILE = "http.url"

#: The interpreter's GIL switch interval while a server runs (s; Python's default is 0.005). A
#: request hops between the event loop and a worker thread several times, and each hop waits for
#: the thread holding the GIL (the graph writer's, the intake's) to be asked to let go: at the
#: default 5 ms, a 0.5 ms query took 8-14 ms as a round trip while the writer ingested 1,000
#: vectors/s; at 0.5 ms, 2 ms (docs/performance.md, "Issue 16").
SWITCH_INTERVAL = 0.0005

#: Feature modules, each with ``routes(ctx: WebContext) -> list[BaseRoute]``; missing ones are skipped.
ROUTE_MODULES = ("mtrr_kg.web.sparql", "mtrr_kg.web.console")


def parse_address(value: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) → (host, port); a malformed value names itself."""
    host, sep, port = value.rpartition(":")
    if not sep or not host:
        raise InputError(f"--http {value!r}: expected HOST:PORT, e.g. {DEFAULT_HTTP}")
    try:
        number = int(port)
    except ValueError:
        raise InputError(f"--http {value!r}: port {port!r} is not a number") from None
    if not 0 <= number <= 65535:
        raise InputError(f"--http {value!r}: port {number} is out of range")
    return host.strip("[]"), number


@dataclass
class WebSettings:
    """What the HTTP features are allowed and limited to (options of ``mtrr serve``)."""

    host: str = "127.0.0.1"
    port: int = 8080
    tokens: OperatorTokens = field(default_factory=OperatorTokens)
    #: Options of individual features (e.g. ``sparql_timeout``), by name; each feature documents its own.
    options: dict[str, Any] = field(default_factory=dict)

    def check(self) -> None:
        """Refuse a non-loopback bind without operator tokens (anyone on the network could command)."""
        if not is_loopback(self.host) and not self.tokens:
            raise InputError(
                f"--http {self.host}:{self.port}: refusing to serve beyond loopback without operator tokens",
                hint="give --operator-token-file FILE or MTRR_OPERATOR_TOKENS, or bind to 127.0.0.1",
            )


@dataclass
class WebContext:
    """What a feature's routes may use: the station (manager, stores) and the settings.

    ``on_shutdown`` callbacks run when the server stops (a feature closes its streams there);
    ``on_stopping`` callbacks run as soon as :meth:`WebServer.stop` is called, in its thread, before
    the server waits for open requests (a feature releases waiting requests there: thread-safe)."""

    station: Station
    settings: WebSettings
    on_shutdown: list[Callable[[], None]] = field(default_factory=list)
    on_stopping: list[Callable[[], None]] = field(default_factory=list)


def create_app(ctx: WebContext, modules: tuple[str, ...] = ROUTE_MODULES) -> Starlette:
    """The ASGI application with the routes of every installed feature module."""
    from starlette.applications import Starlette

    routes: list[BaseRoute] = []
    for name in modules:
        if importlib.util.find_spec(name) is not None:
            routes.extend(importlib.import_module(name).routes(ctx))

    @contextlib.asynccontextmanager
    async def lifespan(app: Starlette) -> AsyncIterator[None]:
        yield
        for callback in ctx.on_shutdown:
            callback()

    app = Starlette(routes=routes, lifespan=lifespan)
    app.state.on_stopping = ctx.on_stopping  # WebServer.stop calls them first
    return app


class WebServer:
    """uvicorn serving ``app`` on an already-bound socket, in a daemon thread."""

    def __init__(self, app: Any, host: str, port: int) -> None:
        import uvicorn

        family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self._sock = socket.socket(family, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        # Accepted connections inherit it: without, a keep-alive client waits ~40 ms per answer
        # (Nagle holds the body behind the headers until the client's delayed ACK).
        self._sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        try:
            self._sock.bind((host, port))
        except OSError as exc:
            self._sock.close()
            raise MtrrError(
                f"--http {host}:{port}: cannot listen ({exc.strerror or exc})",
                hint="choose another port with --http HOST:PORT, or turn the server off with --no-http",
            ) from exc
        self._sock.listen(128)
        self.host = host
        self.port: int = self._sock.getsockname()[1]
        # Open push streams (the console's) never end by themselves: at stop they get 1 s, then are cut.
        config = uvicorn.Config(
            app, log_level="warning", access_log=False, lifespan="on", timeout_graceful_shutdown=1
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._run, name="mtrr-http", daemon=True)
        #: Called first by :meth:`stop`: the ``WebContext.on_stopping`` of an app from :func:`create_app`.
        self.on_stopping: list[Callable[[], None]] = getattr(getattr(app, "state", None), "on_stopping", [])

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}"

    def _run(self) -> None:
        try:
            self._server.run(sockets=[self._sock])
        except Exception:  # the manager keeps running without its web face; say why
            log.exception("HTTP server stopped")

    def start(self, url_file: Path | None = None) -> None:
        """Start serving; with ``url_file``, write the URL there (removed again by :meth:`stop`)."""
        self._url_file = url_file
        self._switch_interval = sys.getswitchinterval()
        sys.setswitchinterval(min(self._switch_interval, SWITCH_INTERVAL))
        self._thread.start()
        if url_file is not None:
            url_file.parent.mkdir(parents=True, exist_ok=True)
            url_file.write_text(self.url + "\n", encoding="utf-8")

    def stop(self, timeout: float = 5.0) -> None:
        for callback in self.on_stopping:
            try:
                callback()
            except Exception:  # stopping goes on regardless
                log.exception("a stop callback of the HTTP server failed")
        self._server.should_exit = True
        self._thread.join(timeout)
        self._sock.close()
        if hasattr(self, "_switch_interval"):
            sys.setswitchinterval(self._switch_interval)
        if getattr(self, "_url_file", None) is not None:
            self._url_file.unlink(missing_ok=True)  # type: ignore[union-attr]


def serve_station(station: Station, settings: WebSettings, url_file: Path | None = None) -> WebServer:
    """Check ``settings``, build the application over ``station`` and start serving it (``mtrr serve``,
    ``mtrr demo --http``); the caller stops the returned server before closing the station."""
    settings.check()
    server = WebServer(create_app(WebContext(station, settings)), settings.host, settings.port)
    server.start(url_file)
    return server


def running_url(data: Path) -> str | None:
    """The URL a running ``mtrr serve`` on ``data`` wrote, or None."""
    try:
        text = (data / URL_FILE).read_text(encoding="utf-8").strip()
    except OSError:
        return None
    return text or None
