"""Reading an untrusted plan (issue 14, item 7): no network, no entity expansion, reads capped while
reading, memory bounded by the limits; each refusal is exit 2 with one message naming the file.

The CLI cases run ``mtrr validate`` as a real process (pipes, ``/dev/stdin``, wall time and memory
measured with ``os.wait4``); the library cases call :func:`mtrr_kg.plan.read_rdf` directly.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from mtrr_kg.errors import InputError
from mtrr_kg.limits import LimitExceeded, Limits, check_plan_work
from mtrr_kg.plan import read_rdf
from tests.conftest import EXAMPLES, free_port

# Each takes seconds (whole-program runs, child processes, large inputs): not in `make check`.
pytestmark = pytest.mark.long

FLEET = str(EXAMPLES / "fleet.ttl")
PLAN = (EXAMPLES / "plan-fig4.ttl").read_text()

#: Generous bounds for one `mtrr validate` run on a shared 2-core machine (a clean run takes ~2 s,
#: ~200 MB); the defects these tests keep closed took minutes and gigabytes.
WALL_S = 60.0
RSS_MB = 700


class Listener:
    """A loopback TCP server counting connections; each is held open, unanswered (a server that
    never answers: a fetch from it would hang)."""

    def __init__(self) -> None:
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.connections = 0
        self._held: list[socket.socket] = []
        threading.Thread(target=self._serve, daemon=True).start()

    def _serve(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except OSError:
                return
            self.connections += 1
            self._held.append(conn)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self.sock.shutdown(socket.SHUT_RDWR)  # wakes the accept() (a bare close does not)
        self.sock.close()
        for conn in self._held:
            conn.close()


@pytest.fixture
def listener() -> Iterator[Listener]:
    server = Listener()
    yield server
    server.close()


def validate(*args: str, stdin: int | None = None) -> tuple[int, str, str, float, float]:
    """Run ``mtrr validate ARGS``: (exit code, stdout, stderr, wall seconds, peak RSS in MB)."""
    return run_measured([sys.executable, "-m", "mtrr_kg", "validate", *args], stdin=stdin)


#: Runs the command given after it and writes its peak RSS (KiB, from ``os.wait4``) to the file named
#: first. Why a wrapper: a child's ``ru_maxrss`` counts the address space it was forked from, and exec
#: keeps that high-water mark, so measured straight from the test process it would read the pytest
#: process's own RSS (735 MB late in a full run) as the command's. Spawned from this small
#: interpreter, the command's figure is its own.
_PEAK_RSS = (
    "import os, sys\n"
    "pid = os.posix_spawn(sys.argv[2], sys.argv[2:], os.environ)\n"
    "_, status, usage = os.wait4(pid, 0)\n"
    "open(sys.argv[1], 'w').write(str(usage.ru_maxrss))\n"
    "code = os.waitstatus_to_exitcode(status)\n"
    "sys.exit(code if code >= 0 else 128 - code)\n"
)


def run_measured(argv: list[str], *, stdin: int | None = None) -> tuple[int, str, str, float, float]:
    """Run ``argv``: (exit code, stdout, stderr, wall seconds, peak RSS in MB of that process, from
    ``os.wait4`` in a small wrapper, see :data:`_PEAK_RSS`). Killed after twice :data:`WALL_S`, so a
    regression cannot hang the suite."""
    start = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="mtrr-rss-") as tmp:
        peak_file = Path(tmp) / "peak"
        process = subprocess.Popen(
            [sys.executable, "-c", _PEAK_RSS, str(peak_file), *argv],
            stdin=stdin if stdin is not None else subprocess.DEVNULL,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            start_new_session=True,  # the timer kills the wrapper and the command together
        )
        timer = threading.Timer(WALL_S * 2, lambda: os.killpg(process.pid, signal.SIGKILL))
        timer.start()
        try:
            out, err = process.communicate()
        finally:
            timer.cancel()
        peak_kib = float(peak_file.read_text()) if peak_file.exists() else 0.0
    wall = time.monotonic() - start
    code = process.returncode
    # The wrapper passes a signal death on as 128 + the signal; give it back as subprocess does.
    if code is not None and code > 128 and code - 128 < 65:
        code = -(code - 128)
    return (code, out.decode(), err.decode(), wall, peak_kib / 1024)


def assert_refused(code: int, err: str, *expected: str) -> None:
    assert code == 2, err
    assert err.startswith("mtrr: error: "), err
    assert "Traceback" not in err
    for text in expected:
        assert text in err, err


# --- no network while parsing ---------------------------------------------------------------------


def test_json_ld_remote_context_is_refused_without_a_fetch(tmp_path: Path, listener: Listener) -> None:
    plan = tmp_path / "plan.jsonld"
    url = f"http://127.0.0.1:{listener.port}/context.jsonld"
    plan.write_text(f'{{"@context": "{url}", "@id": "https://example.org/x", "name": "x"}}')
    code, out, err, wall, _ = validate(str(plan))
    assert_refused(code, err, str(plan), "remote context", url, "--allow-remote-context")
    assert out == ""
    time.sleep(0.2)
    assert listener.connections == 0
    assert wall < WALL_S


@pytest.mark.parametrize(
    "document",
    [
        '{{"@context": [{{"m": "https://example.org/"}}, "{url}"], "@id": "m:x", "m:p": "v"}}',
        '{{"@context": {{"@import": "{url}"}}, "@id": "https://example.org/x"}}',
        '{{"@graph": [{{"@context": "{url}", "@id": "https://example.org/x"}}]}}',
        '{{"@context": {{"p": {{"@id": "https://example.org/p", "@context": "{url}"}}}}, "p": {{}}}}',
    ],
    ids=["in-a-list", "import", "nested-node", "scoped"],
)
def test_every_kind_of_remote_context_is_refused(tmp_path: Path, document: str) -> None:
    path = tmp_path / "plan.jsonld"
    path.write_text(document.format(url="http://127.0.0.1:9/ctx"))
    with pytest.raises(InputError, match=re.escape("remote context 'http://127.0.0.1:9/ctx' refused")):
        read_rdf(path)


def test_inline_json_ld_context_is_read(tmp_path: Path) -> None:
    path = tmp_path / "plan.jsonld"
    path.write_text('{"@context": {"m": "https://example.org/"}, "@id": "m:x", "m:p": "v"}')
    assert len(read_rdf(path)) == 1


def test_allowed_remote_context_is_fetched(tmp_path: Path) -> None:
    # The option does what it says: the parser fetches (here from a loopback port nobody listens on,
    # so the fetch fails at once) and the failure is a clean exit 2.
    plan = tmp_path / "plan.jsonld"
    plan.write_text(f'{{"@context": "http://127.0.0.1:{free_port()}/c", "@id": "https://example.org/x"}}')
    code, _, err, wall, _ = validate(str(plan), "--allow-remote-context")
    assert_refused(code, err, str(plan), "json-ld syntax error", "Connection refused")
    assert wall < WALL_S


# --- no entity expansion --------------------------------------------------------------------------

LAUGHS = """<?xml version="1.0"?>
<!DOCTYPE rdf:RDF [
 <!ENTITY a "aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa">
 <!ENTITY b "&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;&a;">
 <!ENTITY c "&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;&b;">
 <!ENTITY d "&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;&c;">
 <!ENTITY e "&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;&d;">
 <!ENTITY f "&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;&e;">
]>
<rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#" xmlns:m="https://example.org/">
 <rdf:Description rdf:about="https://example.org/x"><m:p>&f;</m:p></rdf:Description>
</rdf:RDF>
"""


def test_rdf_xml_entities_are_refused(tmp_path: Path) -> None:
    plan = tmp_path / "plan.rdf"
    plan.write_text(LAUGHS)
    assert len(LAUGHS) < 1000
    code, _, err, wall, rss = validate(str(plan))
    assert_refused(code, err, f"{plan}, line 3", "entity declarations are refused")
    assert wall < WALL_S and rss < RSS_MB


def test_external_entity_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "plan.owl"
    path.write_text(
        '<?xml version="1.0"?>\n<!DOCTYPE r [ <!ENTITY x SYSTEM "file:///etc/passwd"> ]>\n'
        '<rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#"/>\n'
    )
    with pytest.raises(InputError, match="line 2: RDF/XML entity declarations are refused"):
        read_rdf(path)


def test_rdf_xml_without_entities_is_read(tmp_path: Path) -> None:
    path = tmp_path / "plan.rdf"
    path.write_text(LAUGHS.split("]>\n", 1)[1].replace("&f;", "v"))
    assert len(read_rdf(path)) == 1


# --- reads capped while reading ---------------------------------------------------------------------


def _feed(process_stdin: int, total: int) -> None:
    chunk = b"# " + b"x" * (1 << 20) + b"\n"
    sent = 0
    with os.fdopen(process_stdin, "wb") as stream:
        try:
            while sent < total:
                stream.write(chunk)
                sent += len(chunk)
        except BrokenPipeError:
            pass  # the reader stopped at its limit and exited: what is tested


@pytest.mark.parametrize("target", ["/dev/stdin", "pipe"])
def test_a_pipe_is_read_only_up_to_the_limit(tmp_path: Path, target: str) -> None:
    # 1 GB offered (before the fix all of it was read, 4.9 GB in 8 s, then a MemoryError); the reader
    # must stop after 16 MiB.
    read_end, write_end = os.pipe()
    feeder = threading.Thread(target=_feed, args=(write_end, 1 << 30), daemon=True)
    feeder.start()
    if target == "pipe":
        fifo = tmp_path / "plan.ttl"
        os.mkfifo(fifo)
        # The FIFO's writer is a shell `cat` from our pipe, so the reader sees a named pipe.
        cat = subprocess.Popen(["sh", "-c", f"cat > {fifo}"], stdin=read_end)
        os.close(read_end)
        code, out, err, wall, rss = validate(str(fifo))
        cat.kill()
        cat.wait()
    else:
        code, out, err, wall, rss = validate("/dev/stdin", stdin=read_end)
        os.close(read_end)
    assert_refused(code, err, "more than 16777216 bytes", "limit for RDF input")
    assert out == ""
    assert wall < WALL_S and rss < RSS_MB


def test_a_small_plan_on_stdin_is_validated() -> None:
    read_end, write_end = os.pipe()
    os.write(write_end, PLAN.encode())
    os.close(write_end)
    code, out, err, _, _ = validate("/dev/stdin", "--fleet", FLEET, stdin=read_end)
    os.close(read_end)
    assert (code, out, err) == (0, "conforms: yes\n", "")


# --- memory bounded by the work limits --------------------------------------------------------------


def _list_plan(items: int) -> str:
    return PLAN + "\nm:mission mtrr:note (" + " ".join(str(i) for i in range(items)) + ") .\n"


@pytest.mark.parametrize("items", [300_000, 770_000], ids=["2.9MB", "5.3MB"])
def test_list_heavy_plan_is_refused_within_bounded_time_and_memory(tmp_path: Path, items: int) -> None:
    # fig4 plus one long list: 2.9 MB made the manager take 50 s and 2.4 GB, 5.3 MB exhausted 4 GB in
    # validate; with the triple cap alone the 5.3 MB one still took 25 s (the parser reads a whole
    # collection before it makes a triple), hence the list check before parsing.
    plan = tmp_path / "plan.ttl"
    plan.write_text(_list_plan(items))
    code, _, err, wall, rss = validate(str(plan), "--fleet", FLEET)
    assert_refused(code, err, str(plan), "an RDF list of more than 1000 items", "MTRR_MAX_LIST_ITEMS")
    assert wall < WALL_S and rss < RSS_MB


def test_triple_heavy_plan_is_refused_within_bounded_time_and_memory(tmp_path: Path) -> None:
    plan = tmp_path / "plan.ttl"
    plan.write_text(PLAN + "".join(f"m:mission mtrr:note{i} {i} .\n" for i in range(200_000)))
    code, _, err, wall, rss = validate(str(plan), "--fleet", FLEET)
    assert_refused(code, err, str(plan), "more than 50000 triples", "MTRR_MAX_PLAN_TRIPLES")
    assert wall < WALL_S and rss < RSS_MB


def test_a_list_over_the_list_limit(tmp_path: Path) -> None:
    plan = tmp_path / "plan.ttl"
    plan.write_text(_list_plan(1_001))
    code, _, err, _, _ = validate(str(plan), "--fleet", FLEET)
    assert_refused(code, err, str(plan), "an RDF list of more than 1000 items")
    plan.write_text(_list_plan(1_000))
    code, out, err, _, _ = validate(str(plan), "--fleet", FLEET)
    assert (code, out, err) == (0, "conforms: yes\n", "")


def test_turtle_list_scan_ignores_parentheses_in_strings_iris_and_comments() -> None:
    text = PLAN + (
        '\nm:mission mtrr:note "( a b c d )" , <https://example.org/(x)> ;  # ( 1 2 3 4\n'
        '    mtrr:other ( [ mtrr:p 1, 2, 3, 4 ] "x)"^^xsd:string 2 ) .\n'
    )
    assert len(read_rdf(text, name="plan", max_list_items=3)) > 0  # the one list has 3 items
    with pytest.raises(LimitExceeded, match="more than 2 items") as info:
        read_rdf(text, name="plan", max_list_items=2)
    assert info.value.limit == "max_list_items"


def test_limits_come_from_the_environment(tmp_path: Path) -> None:
    plan = tmp_path / "plan.ttl"
    plan.write_text(_list_plan(5_000))
    env = {**os.environ, "MTRR_MAX_LIST_ITEMS": "5000"}
    done = subprocess.run(
        [sys.executable, "-m", "mtrr_kg", "validate", str(plan), "--fleet", FLEET],
        capture_output=True,
        text=True,
        env=env,
        timeout=WALL_S * 2,
    )
    assert (done.returncode, done.stdout, done.stderr) == (0, "conforms: yes\n", "")


def test_check_plan_work_counts_actions_and_lists() -> None:
    graph = read_rdf(PLAN, name="fig4")
    check_plan_work(graph, "fig4", Limits())  # 33 actions, no list
    with pytest.raises(LimitExceeded, match="fig4: 33 actions, over the limit of 32") as info:
        check_plan_work(graph, "fig4", Limits(max_plan_actions=32))
    assert info.value.limit == "max_plan_actions"
    ring = read_rdf(
        "@prefix rdf: <http://www.w3.org/1999/02/22-rdf-syntax-ns#> .\n"
        "<urn:a> rdf:first 1 ; rdf:rest <urn:b> . <urn:b> rdf:first 2 ; rdf:rest <urn:a> .\n"
        "<urn:x> rdf:first 0 ; rdf:rest <urn:a> .\n",
        name="ring",
    )
    with pytest.raises(LimitExceeded, match="an RDF list of 3 items"):
        check_plan_work(ring, "ring", Limits(max_list_items=2))


def test_the_peak_rss_measured_is_the_commands_own_not_the_test_processs() -> None:
    # Measured straight from a large test process, a small command's ru_maxrss read as the test's
    # own RSS: every bound above then failed late in a full run, whatever the command did.
    ballast = bytearray(800 * 2**20)
    ballast[::4096] = b"x" * len(ballast[::4096])  # touch every page: resident, not just reserved
    code, _, _, _, rss_mb = run_measured([sys.executable, "-c", "pass"])
    assert code == 0
    assert 0 < rss_mb < 200, rss_mb
    del ballast
