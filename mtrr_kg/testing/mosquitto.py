"""A private Mosquitto broker for tests and benchmarks: never the system one, never off 127.0.0.1.

:func:`running_mosquitto` writes a configuration (``listener PORT 127.0.0.1``), starts
``mosquitto -c CONF`` on a free port, waits until the port accepts connections, and stops the broker on
exit. With ``password_file`` the broker refuses anonymous clients; :func:`password_file` makes one with
``mosquitto_passwd``; :func:`make_tls_files` makes a throw-away CA and server certificate for a TLS
listener. :class:`Broker` can ``stop()`` and ``start()`` again on the same port (reconnect tests);
persistence is on, in the temporary folder, so sessions survive a restart.

Point a :class:`~mtrr_kg.transport.mqtt.MqttTransport` (or ``mtrr serve --broker``) at ``broker.url``.
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

from mtrr_kg.testing.network import free_port, wait_for_port

__all__ = [
    "Broker",
    "TlsFiles",
    "make_tls_files",
    "mosquitto_binary",
    "password_file",
    "running_mosquitto",
]

MOSQUITTO_CANDIDATES = ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto")


def mosquitto_binary() -> str | None:
    """Path of the mosquitto broker binary, or None."""
    found = shutil.which("mosquitto")
    if found:
        return found
    return next((p for p in MOSQUITTO_CANDIDATES if os.access(p, os.X_OK)), None)


@dataclass
class Broker:
    """A running private broker: ``url`` is ``mqtt://127.0.0.1:PORT``."""

    host: str
    port: int
    conf: Path
    binary: str
    process: subprocess.Popen[bytes] | None = field(default=None, repr=False)
    tls: bool = False

    @property
    def url(self) -> str:
        return f"{'mqtts' if self.tls else 'mqtt'}://{self.host}:{self.port}"

    def start(self) -> None:
        """Start (or restart) the broker on the same port and wait for it to listen."""
        if self.process is not None and self.process.poll() is None:
            return
        log = (self.conf.parent / "mosquitto.log").open("ab")
        self.process = subprocess.Popen([self.binary, "-c", str(self.conf)], stdout=log, stderr=log)
        log.close()
        try:
            wait_for_port(self.host, self.port, what="mosquitto")
        except RuntimeError:
            self.stop()
            raise

    def stop(self) -> None:
        """Stop the broker (SIGTERM, so it saves its persistence file) and wait for it to exit."""
        if self.process is None:
            return
        if self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait()
        self.process = None


def password_file(folder: Path, users: dict[str, str]) -> Path:
    """A Mosquitto password file for ``users`` (name → password), made with ``mosquitto_passwd``."""
    path = folder / "passwd"
    path.touch()
    path.chmod(0o600)
    tool = shutil.which("mosquitto_passwd") or "/usr/bin/mosquitto_passwd"
    for user, secret in users.items():
        subprocess.run([tool, "-b", str(path), user, secret], check=True, capture_output=True)
    return path


@dataclass(frozen=True)
class TlsFiles:
    """A throw-away certificate authority and a server certificate for 127.0.0.1 (PEM files)."""

    ca: Path
    cert: Path
    key: Path


def make_tls_files(folder: Path) -> TlsFiles:
    """Generate a CA and a server certificate (subjectAltName IP:127.0.0.1) with ``openssl``."""
    folder.mkdir(parents=True, exist_ok=True)
    ca, ca_key = folder / "ca.pem", folder / "ca.key"
    cert, key, csr = folder / "server.pem", folder / "server.key", folder / "server.csr"
    ext = folder / "san.ext"
    ext.write_text("subjectAltName=IP:127.0.0.1\n")

    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True)

    openssl("req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "2", "-subj", "/CN=mtrr test CA",
            "-keyout", str(ca_key), "-out", str(ca))  # fmt: skip
    openssl("req", "-newkey", "rsa:2048", "-nodes", "-subj", "/CN=127.0.0.1", "-keyout", str(key),
            "-out", str(csr))  # fmt: skip
    openssl("x509", "-req", "-in", str(csr), "-CA", str(ca), "-CAkey", str(ca_key), "-CAcreateserial",
            "-days", "2", "-extfile", str(ext), "-out", str(cert))  # fmt: skip
    return TlsFiles(ca, cert, key)


@contextmanager
def running_mosquitto(
    tmp_path: Path,
    *,
    password_file: Path | None = None,
    tls: TlsFiles | None = None,
    acl_file: Path | None = None,
) -> Iterator[Broker]:
    """Run a private Mosquitto on a free 127.0.0.1 port for the duration of the ``with`` block.

    With ``tls`` the listener speaks TLS only (``broker.url`` is ``mqtts://…``); with ``acl_file``
    the broker enforces that access control list. Raises RuntimeError if the binary is missing or
    the broker does not start.
    """
    binary = mosquitto_binary()
    if binary is None:
        raise RuntimeError("mosquitto is not installed")
    folder = tmp_path / "mosquitto"
    folder.mkdir(parents=True, exist_ok=True)
    port = free_port()
    lines = [
        f"listener {port} 127.0.0.1",
        "persistence true",
        f"persistence_location {folder}/",
        "max_queued_messages 100000",
        "max_inflight_messages 100",
        # Without it the broker's Nagle + delayed ACKs add ~40 ms to every QoS 1 hand-over.
        "set_tcp_nodelay true",
    ]
    if os.geteuid() == 0:
        # Started as root, mosquitto switches to user "mosquitto", which cannot read pytest's 0700
        # temporary folders (password file, persistence): stay the invoking user.
        lines.append("user root")
    if tls is not None:
        lines += [f"cafile {tls.ca}", f"certfile {tls.cert}", f"keyfile {tls.key}"]
    if password_file is None:
        lines.append("allow_anonymous true")
    else:
        lines += ["allow_anonymous false", f"password_file {password_file}"]
    if acl_file is not None:
        lines.append(f"acl_file {acl_file}")
    conf = folder / "mosquitto.conf"
    conf.write_text("\n".join(lines) + "\n")
    broker = Broker("127.0.0.1", port, conf, binary, tls=tls is not None)
    broker.start()
    try:
        yield broker
    finally:
        broker.stop()
