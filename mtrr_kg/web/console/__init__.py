"""The operator's console: a live mission view in the browser, served by ``mtrr serve`` (docs/console.md).

Routes (all under ``/console``): the page and its static files (ours under ``mtrr_kg/web/static``,
Leaflet's from the installed ``xstatic-leaflet`` package: no CDN, no tiles unless ``--tiles URL``),
``api/state`` (a snapshot), ``api/events`` (the push stream, Server-Sent Events), ``api/session``,
``api/login`` / ``api/logout`` (the operator cookie), ``api/command`` (every command) and
``api/audit`` (the latest audited commands).

The state is fed by the manager's observer hooks (:mod:`.feed`), never by polling the stores; who may
read and command is decided by :mod:`.sessions`.
"""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any

from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import BaseRoute, Mount, Route
from starlette.staticfiles import StaticFiles

from mtrr_kg.web.console.commands import Commands, answer, read_json, refused
from mtrr_kg.web.console.feed import ConsoleFeed
from mtrr_kg.web.console.sessions import COOKIE, SESSION_SECONDS, Refused, Sessions
from mtrr_kg.web.console.state import ConsoleState
from mtrr_kg.web.console.stream import Hub, response

if TYPE_CHECKING:
    from mtrr_kg.web.server import WebContext

STATIC = Path(__file__).resolve().parent.parent / "static"
#: Options of ``WebSettings.options`` this feature reads.
OPT_TILES = "console_tiles"  # a tile URL template ({z}/{x}/{y}); None: no tiles (plain background)
OPT_TRAIL = "console_trail_seconds"


def check_tiles(url: str) -> str:
    """A ``--tiles`` URL template, checked: http(s) with ``{z}``, ``{x}`` and ``{y}``; InputError
    otherwise (the browser, not the station, fetches the tiles)."""
    from urllib.parse import urlsplit

    from mtrr_kg.errors import InputError

    parts = urlsplit(url)
    if parts.scheme not in ("http", "https") or not parts.netloc:
        raise InputError(f"--tiles {url!r}: expected an http(s) URL template")
    missing = [p for p in ("{z}", "{x}", "{y}") if p not in url]
    if missing:
        raise InputError(f"--tiles {url!r}: the template lacks {', '.join(missing)}")
    return url


def leaflet_dir() -> Path:
    """Leaflet's files, as installed by the ``xstatic-leaflet`` package."""
    import xstatic.pkg.leaflet

    return Path(xstatic.pkg.leaflet.BASE_DIR)


def _security_headers(tiles: str | None) -> dict[str, str]:
    img = "'self' data:"
    if tiles:
        from urllib.parse import urlsplit

        parts = urlsplit(tiles)
        img += f" {parts.scheme}://{parts.netloc}"
    return {
        # Everything from this server only: a page that cannot load or send anything elsewhere.
        "Content-Security-Policy": (
            f"default-src 'self'; img-src {img}; style-src 'self' 'unsafe-inline'; "
            "connect-src 'self'; frame-ancestors 'none'; base-uri 'none'; form-action 'self'"
        ),
        "X-Content-Type-Options": "nosniff",
        "Referrer-Policy": "no-referrer",
        "Cache-Control": "no-store",
    }


class Console:
    """One console: its state, feed, push hub, sessions and commands, over the context's station."""

    def __init__(self, ctx: WebContext) -> None:
        options = ctx.settings.options
        self.tiles: str | None = options.get(OPT_TILES)
        self.state = ConsoleState(trail_seconds=float(options.get(OPT_TRAIL, 600.0)))
        station = ctx.station
        self.feed = ConsoleFeed(station.manager, self.state)
        self.feed.attach()
        self.hub = Hub(self.state)
        ctx.on_shutdown.append(self.hub.close)
        self.sessions = Sessions(ctx.settings.tokens)
        self.audit = station.audit
        self.audit.listeners.append(lambda rec: self.state.add_command(rec.to_json()))
        limits = station.manager.limits
        self.commands = Commands(
            station.channel,
            self.audit,
            self.state,
            self.sessions,
            max_body=2 * limits.max_plan_bytes + 65536,
        )
        self.headers = _security_headers(self.tiles)

    # ------------------------------------------------------------------ pages
    async def page(self, request: Request) -> Response:
        text = (STATIC / "console.html").read_text(encoding="utf-8")
        config = {"tiles": self.tiles, "tokens": bool(self.sessions.tokens)}
        text = text.replace("{{config}}", html.escape(json.dumps(config), quote=True))
        return HTMLResponse(text, headers=self.headers)

    async def state_json(self, request: Request) -> Response:
        try:
            self.sessions.check_read(request)
        except Refused as exc:
            return refused(exc)
        return JSONResponse(self.state.snapshot(), headers={"Cache-Control": "no-store"})

    async def events(self, request: Request) -> Response:
        try:
            self.sessions.check_read(request)
        except Refused as exc:
            return refused(exc)
        return response(self.hub, request)

    async def audit_json(self, request: Request) -> Response:
        try:
            self.sessions.check_read(request)
        except Refused as exc:
            return refused(exc)
        from starlette.concurrency import run_in_threadpool

        rows = await run_in_threadpool(self.audit.commands, 100)
        return JSONResponse({"commands": [r.to_json() for r in rows]}, headers={"Cache-Control": "no-store"})

    # ------------------------------------------------------------------ sessions
    async def session(self, request: Request) -> Response:
        s = self.sessions.session(request)
        body: dict[str, Any] = {
            "operator": s.operator if s else None,
            "csrf": s.csrf if s else None,
            "tokens": bool(self.sessions.tokens),
        }
        return JSONResponse(body, headers={"Cache-Control": "no-store"})

    async def login(self, request: Request) -> Response:
        try:
            origin = request.headers.get("origin")
            if origin and not origin.endswith("//" + request.headers.get("host", "")):
                raise Refused(403, f"cross-site login from {origin} refused")
            body = await read_json(request, 4096)
            token = body.get("token")
            if not isinstance(token, str) or not token:
                raise Refused(400, "field 'token' is required")
            sid, s = self.sessions.login(token)
        except Refused as exc:
            return refused(exc)
        out = answer(True, None, {"operator": s.operator, "csrf": s.csrf})
        secure = request.url.scheme == "https" or request.headers.get("x-forwarded-proto") == "https"
        out.set_cookie(
            COOKIE,
            sid,
            max_age=SESSION_SECONDS,
            path="/console",
            httponly=True,
            samesite="strict",
            secure=secure,
        )
        return out

    async def logout(self, request: Request) -> Response:
        self.sessions.logout(request.cookies.get(COOKIE))
        out = answer(True, None, {})
        out.delete_cookie(COOKIE, path="/console")
        return out

    async def command(self, request: Request) -> Response:
        return await self.commands.handle(request)

    def routes(self) -> list[BaseRoute]:
        return [
            Route("/", lambda r: RedirectResponse("/console/", 307)),
            Route("/favicon.ico", lambda r: Response(status_code=204)),
            Route("/console", lambda r: RedirectResponse("/console/", 307)),
            Route("/console/", self.page),
            Route("/console/api/state", self.state_json),
            Route("/console/api/events", self.events),
            Route("/console/api/audit", self.audit_json),
            Route("/console/api/session", self.session),
            Route("/console/api/login", self.login, methods=["POST"]),
            Route("/console/api/logout", self.logout, methods=["POST"]),
            Route("/console/api/command", self.command, methods=["POST"]),
            Mount("/console/static", StaticFiles(directory=STATIC), name="console-static"),
            Mount("/console/leaflet", StaticFiles(directory=leaflet_dir()), name="leaflet"),
        ]


def routes(ctx: WebContext) -> list[BaseRoute]:
    """The console's routes (``mtrr_kg.web.server.ROUTE_MODULES``)."""
    return Console(ctx).routes()
