"""The HTTP server shell of ``mtrr serve``: addresses, operator tokens, the loopback rule, binding."""

from __future__ import annotations

import socket
from pathlib import Path

import httpx
import pytest

from mtrr_kg.errors import InputError, MtrrError
from mtrr_kg.web.access import OperatorTokens, is_loopback
from mtrr_kg.web.server import WebServer, WebSettings, parse_address, running_url


def test_parse_address() -> None:
    assert parse_address("127.0.0.1:8080") == ("127.0.0.1", 8080)
    assert parse_address("[::1]:0") == ("::1", 0)
    for bad in ("8080", "host:", "host:x", "host:70000"):
        with pytest.raises(InputError, match="--http"):
            parse_address(bad)


def test_tokens_parse_and_identify() -> None:
    tokens = OperatorTokens.parse("# ops\nalice:0123456789abcdef\nbob:fedcba9876543210\n", "f")
    assert tokens.who("0123456789abcdef") == "alice"
    assert tokens.who("fedcba9876543210") == "bob"
    assert tokens.who("nope") is None and tokens.who(None) is None
    with pytest.raises(InputError, match="entry 1 is not NAME:TOKEN"):
        OperatorTokens.parse("alice", "f")
    with pytest.raises(InputError, match="shorter than 16"):
        OperatorTokens.parse("alice:short", "f")
    with pytest.raises(InputError, match="named twice"):
        OperatorTokens.parse("a:0123456789abcdef,a:0123456789abcdeg", "env")


def test_tokens_from_env(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MTRR_OPERATOR_TOKENS", "carol:0123456789abcdef")
    assert OperatorTokens.load().who("0123456789abcdef") == "carol"
    monkeypatch.delenv("MTRR_OPERATOR_TOKENS")
    assert not OperatorTokens.load()


def test_non_loopback_without_tokens_is_refused() -> None:
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.2")
    with pytest.raises(InputError, match="beyond loopback without operator tokens"):
        WebSettings("0.0.0.0", 8080).check()
    WebSettings("0.0.0.0", 8080, OperatorTokens({"a": "0123456789abcdef"})).check()
    WebSettings("127.0.0.1", 8080).check()


def test_port_in_use_is_a_clear_error() -> None:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(MtrrError, match=f"127.0.0.1:{port}: cannot listen"):
            WebServer(object(), "127.0.0.1", port)


def test_server_serves_and_publishes_its_url(tmp_path: Path) -> None:
    from starlette.applications import Starlette
    from starlette.responses import PlainTextResponse
    from starlette.routing import Route

    app = Starlette(routes=[Route("/ping", lambda request: PlainTextResponse("pong"))])
    server = WebServer(app, "127.0.0.1", 0)
    assert server.port != 0
    server.start(tmp_path / "http.url")
    try:
        assert running_url(tmp_path) == server.url
        for _ in range(50):
            try:
                response = httpx.get(server.url + "/ping", timeout=1)
                break
            except httpx.TransportError:
                import time

                time.sleep(0.1)
        assert response.text == "pong"
    finally:
        server.stop()
    assert running_url(tmp_path) is None


def test_keep_alive_answers_are_not_held_back_by_nagle(tmp_path: Path) -> None:
    """Regression: without TCP_NODELAY a keep-alive client waited ~40 ms for every answer (the body
    sat behind the headers until the client's delayed ACK), which made every SPARQL round trip slow."""
    import statistics
    import time

    from starlette.applications import Starlette
    from starlette.responses import PlainTextResponse
    from starlette.routing import Route

    app = Starlette(routes=[Route("/ping", lambda request: PlainTextResponse("pong"))])
    server = WebServer(app, "127.0.0.1", 0)
    assert server._sock.getsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY)
    server.start()
    try:
        with httpx.Client(timeout=5) as client:
            for _ in range(50):
                try:
                    client.get(server.url + "/ping")
                    break
                except httpx.TransportError:
                    time.sleep(0.1)
            times = []
            for _ in range(20):
                started = time.perf_counter()
                assert client.get(server.url + "/ping").text == "pong"
                times.append(time.perf_counter() - started)
        assert statistics.median(times) < 0.038  # a delayed ACK is at least 40 ms on Linux
    finally:
        server.stop()
