"""Secrets kept out of what is printed: passwords in URLs, in messages and in log lines.

Store and broker URLs may carry credentials (``postgresql+psycopg://user:PASSWORD@host/db``,
``sparql+http://user:PASSWORD@host/…``). Everything mtrr-kg prints — log lines, error messages, the
``station open`` line — shows them with the password replaced by ``***``. :func:`url` masks one URL,
:func:`text` every URL inside a message, and :class:`RedactingFilter` does the same to every log
record it sees (``mtrr serve`` installs it on its log handler, so a library message that repeats a
URL is masked too).
"""

from __future__ import annotations

import logging
import re

MASK = "***"

# scheme://user:password@ — the password is everything up to the last "@" before the host (a
# password may itself hold "@" or ":"); user names never hold ":" in a URL.
_USERINFO = re.compile(r"(?P<head>[A-Za-z][A-Za-z0-9+.\-]*://[^\s:/@'\"]*):(?P<password>[^\s/'\"]*)@")


def url(value: str) -> str:
    """``value`` with the password of its ``user:password@`` part, if any, replaced by ``***``."""
    return text(value)


def text(message: str) -> str:
    """``message`` with the password of every URL in it replaced by ``***``."""
    if "@" not in message:
        return message
    return _USERINFO.sub(lambda m: f"{m.group('head')}:{MASK}@", message)


class RedactingFilter(logging.Filter):
    """A logging filter that masks URL passwords in a record's message (arguments included) and in the
    text of its exception. It never drops a record."""

    def filter(self, record: logging.LogRecord) -> bool:
        try:
            message = record.getMessage()
        except Exception:  # a malformed record is logging's business, not ours
            return True
        masked = text(message)
        if masked != message:
            record.msg, record.args = masked, None
        if record.exc_info and record.exc_info[1] is not None:
            formatted = logging.Formatter().formatException(record.exc_info)
            masked_exc = text(formatted)
            if masked_exc != formatted:
                # The formatted traceback is cached on the record, so the handler prints ours.
                record.exc_text = masked_exc
        return True
