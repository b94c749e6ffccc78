"""Who may do what over HTTP: named operator tokens, and the loopback rule.

Tokens come from ``--operator-token-file FILE`` (one ``NAME:TOKEN`` per line, ``#`` comments) or from
``MTRR_OPERATOR_TOKENS`` (``NAME:TOKEN`` pairs separated by commas). Read-only views need no token on
loopback; every state-changing request needs one. Binding to a non-loopback address without any token is
refused before the server starts.
"""

from __future__ import annotations

import hmac
import ipaddress
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from mtrr_kg.errors import InputError

ENV_TOKENS = "MTRR_OPERATOR_TOKENS"


@dataclass(frozen=True)
class OperatorTokens:
    """Named secrets; :meth:`who` answers the name a presented token belongs to, in constant time."""

    tokens: Mapping[str, str] = field(default_factory=dict)

    def __bool__(self) -> bool:
        return bool(self.tokens)

    def who(self, presented: str | None) -> str | None:
        """The operator's name for ``presented``, or None when it matches no token."""
        if not presented:
            return None
        found = None
        for name, secret in self.tokens.items():
            # compare_digest on every token: the time taken does not tell which prefix matched.
            if hmac.compare_digest(presented.encode(), secret.encode()):
                found = name
        return found

    @classmethod
    def parse(cls, text: str, source: str) -> OperatorTokens:
        """Parse ``NAME:TOKEN`` entries (lines or commas); a malformed entry is an InputError naming it."""
        tokens: dict[str, str] = {}
        for n, raw in enumerate(text.replace(",", "\n").splitlines(), start=1):
            entry = raw.strip()
            if not entry or entry.startswith("#"):
                continue
            name, sep, secret = entry.partition(":")
            name, secret = name.strip(), secret.strip()
            if not sep or not name or not secret:
                raise InputError(f"{source}: entry {n} is not NAME:TOKEN")
            if len(secret) < 16:
                raise InputError(f"{source}: the token of {name!r} is shorter than 16 characters")
            if name in tokens:
                raise InputError(f"{source}: operator {name!r} is named twice")
            tokens[name] = secret
        return cls(tokens)

    @classmethod
    def load(cls, path: str | os.PathLike[str] | None = None) -> OperatorTokens:
        """Tokens from ``path`` if given, else from ``$MTRR_OPERATOR_TOKENS``, else none."""
        if path is not None:
            p = Path(path)
            try:
                text = p.read_text(encoding="utf-8")
            except (OSError, UnicodeDecodeError) as exc:
                raise InputError(f"{p}: cannot read the operator token file ({exc})") from exc
            return cls.parse(text, str(p))
        env = os.environ.get(ENV_TOKENS)
        return cls.parse(env, ENV_TOKENS) if env else cls()


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False
