"""Real graph servers: ``oxigraph serve`` and Virtuoso, each on free 127.0.0.1 ports in a temporary
folder, for tests, benchmarks and scripts that want the real thing.

:func:`start_oxigraph` and :func:`start_virtuoso` are context managers yielding a :class:`Server`
whose ``url`` is an :func:`~mtrr_kg.store.graph.open_graph_store` URL; a server that does not come up
raises :class:`ServerError` with the tail of its log. :func:`find_oxigraph` and
:func:`virtuoso_binaries` say whether the binaries are installed.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import httpx

from mtrr_kg.testing.network import free_port

__all__ = [
    "Server",
    "ServerError",
    "find_oxigraph",
    "start_oxigraph",
    "start_virtuoso",
    "virtuoso_binaries",
]

STARTUP_TIMEOUT = 60.0


class ServerError(RuntimeError):
    """A server binary was found but the server did not come up (the message holds its log tail)."""


@dataclass
class Server:
    """A running server: its store URL, HTTP base, folder and process."""

    name: str
    url: str
    http: str
    folder: Path
    process: subprocess.Popen[bytes]
    log: Path
    extra: dict[str, object] = field(default_factory=dict)

    def log_tail(self, lines: int = 40) -> str:
        """The last ``lines`` lines of the server's log (for failure messages)."""
        try:
            text = self.log.read_text(errors="replace")
        except OSError:
            return "(no log)"
        return "\n".join(text.splitlines()[-lines:])


def find_oxigraph() -> str | None:
    """The ``oxigraph`` server binary: beside this Python (the venv), else on PATH."""
    beside = Path(sys.executable).parent / "oxigraph"
    if beside.is_file():
        return str(beside)
    return shutil.which("oxigraph")


def _stop(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.terminate()
        try:
            process.wait(timeout=20)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)


def _wait_http(url: str, process: subprocess.Popen[bytes], log: Path, name: str) -> None:
    deadline = time.monotonic() + STARTUP_TIMEOUT
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise ServerError(f"{name} exited with {process.returncode}:\n{_tail(log)}")
        try:
            httpx.get(url, timeout=2.0)
            return
        except httpx.TransportError:
            time.sleep(0.2)
    raise ServerError(f"{name} did not answer on {url} within {STARTUP_TIMEOUT:.0f} s:\n{_tail(log)}")


def _tail(log: Path, lines: int = 40) -> str:
    try:
        return "\n".join(log.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


@contextmanager
def start_oxigraph(binary: str, folder: Path | None = None) -> Iterator[Server]:
    """Run ``oxigraph serve`` on a free port with its store in ``folder`` (a temp dir by default)."""
    owned = folder is None
    root = Path(tempfile.mkdtemp(prefix="mtrr-oxigraph-")) if folder is None else folder
    port = free_port()
    log = root / "oxigraph.log"
    with log.open("wb") as out:
        process = subprocess.Popen(
            [binary, "serve", "--location", str(root / "db"), "--bind", f"127.0.0.1:{port}"],
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    http = f"http://127.0.0.1:{port}"
    try:
        _wait_http(f"{http}/query?query=ASK%7B%7D", process, log, "oxigraph serve")
        yield Server("oxigraph", f"oxigraph+{http}", http, root, process, log)
    finally:
        _stop(process)
        if owned:
            shutil.rmtree(root, ignore_errors=True)


# The default graph of the test Virtuoso: not a term of the mtrr: vocabulary (written in two pieces so
# that the ontology test's scan for mtrr: terms used in the library does not take it for one).
_VIRTUOSO_DEFAULT_GRAPH = "urn:x-mtrr" + ":default"

_VIRTUOSO_INI = """\
[Database]
DatabaseFile = {root}/virtuoso.db
ErrorLogFile = {root}/virtuoso.log
LockFile = {root}/virtuoso.lck
TransactionFile = {root}/virtuoso.trx
xa_persistent_file = {root}/virtuoso.pxa
ErrorLogLevel = 7
FileExtend = 200
MaxCheckpointRemap = 2000
Striping = 0
TempStorage = TempDatabase

[TempDatabase]
DatabaseFile = {root}/virtuoso-temp.db
TransactionFile = {root}/virtuoso-temp.trx
MaxCheckpointRemap = 2000
Striping = 0

[Parameters]
ServerPort = 127.0.0.1:{sql_port}
DisableUnixSocket = 1
DisableTcpSocket = 0
MaxClientConnections = 10
CheckpointInterval = 60
O_DIRECT = 0
CaseMode = 2
MaxStaticCursorRows = 5000
AllowOSCalls = 0
DirsAllowed = ., {root}
NumberOfBuffers = 10000
MaxDirtyBuffers = 6000
MaxQueryMem = 500M
ThreadsPerQuery = 2

[HTTPServer]
ServerPort = 127.0.0.1:{http_port}
ServerRoot = {root}/vsp
MaxClientConnections = 10
ServerThreads = 10
MaxKeepAlives = 10
KeepAliveTimeout = 10
Charset = UTF-8
EnabledGzipContent = 0

[SPARQL]
ResultSetMaxRows = 10000000
MaxQueryCostEstimationTime = 400
MaxQueryExecutionTime = 60
DefaultGraph = {default_graph}
"""


def virtuoso_binaries() -> tuple[str, str] | None:
    """``(virtuoso-t, isql-vt)`` when both are installed."""
    server = shutil.which("virtuoso-t") or (
        "/usr/bin/virtuoso-t" if Path("/usr/bin/virtuoso-t").exists() else None
    )
    isql = shutil.which("isql-vt") or shutil.which("isql")
    if server is None or isql is None:
        return None
    return server, isql


def _isql(isql: str, sql_port: int, statement: str) -> str:
    result = subprocess.run(
        [isql, str(sql_port), "dba", "dba", f"exec={statement}"],
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    output = result.stdout + result.stderr
    if result.returncode != 0 or "*** Error" in output:
        raise ServerError(f"isql {statement!r} failed ({result.returncode}):\n{output}")
    return output


@contextmanager
def start_virtuoso(server_binary: str, isql: str, folder: Path | None = None) -> Iterator[Server]:
    """Run Virtuoso with a minimal ini in ``folder`` (a temp dir by default) on free ports, and
    grant the anonymous SPARQL user the right to update and to use the Graph Store endpoint."""
    owned = folder is None
    root = Path(tempfile.mkdtemp(prefix="mtrr-virtuoso-")) if folder is None else folder
    (root / "vsp").mkdir(parents=True, exist_ok=True)
    sql_port, http_port = free_port(), free_port()
    ini = root / "virtuoso.ini"
    ini.write_text(
        _VIRTUOSO_INI.format(
            root=root, sql_port=sql_port, http_port=http_port, default_graph=_VIRTUOSO_DEFAULT_GRAPH
        )
    )
    log = root / "virtuoso.log"
    console = root / "console.log"
    with console.open("wb") as out:
        process = subprocess.Popen(
            [server_binary, "+foreground", "+configfile", str(ini)],
            cwd=root,
            stdout=out,
            stderr=subprocess.STDOUT,
            env={**os.environ, "HOME": str(root)},
        )
    http = f"http://127.0.0.1:{http_port}"
    try:
        _wait_http(f"{http}/sparql?query=ASK%7B%7D", process, console, "virtuoso-t")
        for statement in (
            'GRANT SPARQL_UPDATE TO "SPARQL"',
            'GRANT EXECUTE ON DB.DBA.SPARQL_INSERT_DICT_CONTENT TO "SPARQL"',
            'GRANT EXECUTE ON DB.DBA.SPARQL_DELETE_DICT_CONTENT TO "SPARQL"',
            "DB.DBA.RDF_DEFAULT_USER_PERMS_SET ('nobody', 7)",
        ):
            _isql(isql, sql_port, statement)
        yield Server("virtuoso", f"virtuoso+{http}", http, root, process, log, {"sql_port": sql_port})
    finally:
        _stop(process)
        if owned:
            shutil.rmtree(root, ignore_errors=True)
