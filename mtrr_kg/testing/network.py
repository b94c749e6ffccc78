"""Loopback ports for the private servers a test starts (never anything but 127.0.0.1)."""

from __future__ import annotations

import socket
import time

__all__ = ["LOOPBACK", "free_port", "wait_for_port"]

#: The only address the rig's servers listen on and its helpers connect to.
LOOPBACK = "127.0.0.1"


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        port: int = s.getsockname()[1]
        return port


def wait_for_port(host: str, port: int, timeout: float = 10.0, *, what: str = "the server") -> None:
    """Return once ``host:port`` accepts TCP connections; RuntimeError after ``timeout`` seconds.

    Raises:
        ValueError: ``host`` is not a loopback address (the rig never reaches the network).
    """
    if host not in (LOOPBACK, "localhost", "::1"):
        raise ValueError(f"wait_for_port: {host!r} is not a loopback address")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex((host, port)) == 0:
                return
        time.sleep(0.05)
    raise RuntimeError(f"{what} did not listen on {host}:{port} within {timeout} s")
