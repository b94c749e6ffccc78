"""Who is asking: operator tokens (``Authorization: Bearer``), login sessions (an HttpOnly cookie) and
the CSRF check of state-changing requests.

- Reading (the page, the state, the push stream) needs nothing from a loopback peer; from any other
  address it needs a token or a session, like a command.
- Every command needs an operator: a valid bearer token, or a session cookie set by the login form.
- A command authenticated by the cookie must also carry the session's CSRF token in the
  ``X-CSRF-Token`` header (a page of another site can make the browser send the cookie, but cannot
  read the token); any command whose ``Origin`` header names another host is refused. A bearer token
  is never sent by a browser on its own, so it needs no CSRF token.

Sessions live in memory: a restart of ``mtrr serve`` logs every browser out (they log in again).
"""

from __future__ import annotations

import hmac
import secrets
import threading
import time
from dataclasses import dataclass
from urllib.parse import urlsplit

from starlette.requests import Request

from mtrr_kg.web.access import OperatorTokens, is_loopback

COOKIE = "mtrr_session"
CSRF_HEADER = "x-csrf-token"
#: A session ends this long after its login (seconds).
SESSION_SECONDS = 12 * 3600


@dataclass(frozen=True)
class Session:
    operator: str
    csrf: str
    expires: float


class Refused(Exception):
    """A request that may not proceed: ``status`` (401, 403) and the reason, for the JSON answer."""

    def __init__(self, status: int, message: str) -> None:
        super().__init__(message)
        self.status = status
        self.message = message


class Sessions:
    """Login sessions by opaque id (the cookie's value), and the checks of the module docstring."""

    def __init__(self, tokens: OperatorTokens) -> None:
        self.tokens = tokens
        self._by_id: dict[str, Session] = {}
        self._lock = threading.Lock()

    def login(self, token: str) -> tuple[str, Session]:
        """A new session for the operator ``token`` belongs to; :class:`Refused` (401) otherwise."""
        operator = self.tokens.who(token)
        if operator is None:
            raise Refused(401, "unknown operator token")
        session = Session(operator, secrets.token_urlsafe(24), time.time() + SESSION_SECONDS)
        sid = secrets.token_urlsafe(32)
        with self._lock:
            now = time.time()
            self._by_id = {k: s for k, s in self._by_id.items() if s.expires > now}
            self._by_id[sid] = session
        return sid, session

    def logout(self, sid: str | None) -> None:
        if sid:
            with self._lock:
                self._by_id.pop(sid, None)

    def session(self, request: Request) -> Session | None:
        """The live session the request's cookie names, or None."""
        sid = request.cookies.get(COOKIE)
        if not sid:
            return None
        with self._lock:
            s = self._by_id.get(sid)
        return s if s is not None and s.expires > time.time() else None

    def bearer(self, request: Request) -> str | None:
        """The operator named by a valid ``Authorization: Bearer`` token; :class:`Refused` (401) for
        a token that is presented but unknown; None when there is none."""
        header = request.headers.get("authorization", "")
        scheme, _, value = header.partition(" ")
        if not header:
            return None
        if scheme.lower() != "bearer" or not value.strip():
            raise Refused(401, "Authorization must be 'Bearer TOKEN'")
        operator = self.tokens.who(value.strip())
        if operator is None:
            raise Refused(401, "unknown operator token")
        return operator

    def operator(self, request: Request) -> str | None:
        """Who the request comes from (a token name), or None for an anonymous request."""
        who = self.bearer(request)
        if who is not None:
            return who
        s = self.session(request)
        return s.operator if s is not None else None

    def check_read(self, request: Request) -> None:
        """Reading is free on loopback; elsewhere it needs an operator (:class:`Refused` 401)."""
        peer = request.client.host if request.client is not None else ""
        if is_loopback(peer):
            return
        if self.operator(request) is None:
            raise Refused(401, "reading the console from another machine needs an operator token")

    def check_command(self, request: Request) -> str:
        """The operator allowed to command, after the token/session and CSRF checks; :class:`Refused`
        (401 no operator, 403 cross-site or missing CSRF token) otherwise."""
        origin = request.headers.get("origin")
        if origin and origin != "null":
            host = urlsplit(origin).netloc
            if host != request.headers.get("host", ""):
                raise Refused(403, f"cross-site request from {origin} refused")
        who = self.bearer(request)
        if who is not None:
            return who
        s = self.session(request)
        if s is None:
            if not self.tokens:
                raise Refused(
                    401,
                    "commands need an operator token, and this server has none: "
                    "start mtrr serve with --operator-token-file FILE or MTRR_OPERATOR_TOKENS",
                )
            raise Refused(401, "commands need an operator token: log in first")
        presented = request.headers.get(CSRF_HEADER, "")
        if not hmac.compare_digest(presented.encode(), s.csrf.encode()):
            raise Refused(403, "missing or wrong CSRF token (reload the page)")
        return s.operator
