"""The README's "Quick use", run word for word in the order written on a fresh clone (issue 13 item 1).

A fresh clone here is an empty folder holding ``examples/``: ``mtrr demo`` runs first (what ``make demo``
runs), then every command of the block, each with the exit code the README gives it (0 unless its
comment says ``exits N``). Only the broker is changed: a private Mosquitto instead of 127.0.0.1:1883.
"""

from __future__ import annotations

import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.conftest import REPO
from tests.mosquitto import Broker, mosquitto

__all__ = ["mosquitto"]

MTRR = [sys.executable, "-m", "mtrr_kg"]
README_BROKER = "mqtt://127.0.0.1:1883"


def quick_use() -> list[tuple[list[str], int]]:
    """The ``mtrr`` commands of the README's Quick use block: (arguments, expected exit code)."""
    text = (REPO / "README.md").read_text()
    section = text.split("## Quick use", 1)[1].split("\n## ", 1)[0]
    block = re.search(r"```sh\n(.*?)```", section, re.S)
    assert block is not None, "README: Quick use has no sh block"
    commands = []
    for line in block.group(1).splitlines():
        if not line.startswith(".venv/bin/mtrr "):
            continue
        command, _, comment = line.partition("  #")
        code = re.search(r"exits (\d)", comment)
        commands.append((shlex.split(command)[1:], int(code.group(1)) if code else 0))
    return commands


def _env(broker: Broker) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("MTRR_")}
    env.update(PYTHONPATH=str(REPO), MTRR_BROKER=broker.url, MTRR_HTTP="127.0.0.1:0", COLUMNS="80")
    return env


@pytest.fixture
def clone(tmp_path: Path) -> Path:
    (tmp_path / "examples").symlink_to(REPO / "examples")
    return tmp_path


class Background:
    """A long-running command of the README (serve, sim), waited for until it logs ``ready``."""

    def __init__(self, args: list[str], cwd: Path, env: dict[str, str], ready: bytes) -> None:
        self.log = cwd / f"{args[0]}.log"
        self.proc = subprocess.Popen(
            [*MTRR, *args], cwd=cwd, env=env, stdout=subprocess.DEVNULL, stderr=self.log.open("wb")
        )
        deadline = time.monotonic() + 60
        while ready not in self.log.read_bytes():
            assert self.proc.poll() is None and time.monotonic() < deadline, self.log.read_text()
            time.sleep(0.1)

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def background() -> Iterator[list[Background]]:
    started: list[Background] = []
    yield started
    for b in reversed(started):
        b.stop()


@pytest.mark.real
def test_readme_quick_use_works_in_order_on_a_fresh_clone(
    clone: Path, mosquitto: Broker, background: list[Background]
) -> None:
    env = _env(mosquitto)

    def run(args: list[str]) -> subprocess.CompletedProcess[str]:
        return subprocess.run([*MTRR, *args], cwd=clone, env=env, capture_output=True, text=True, timeout=300)

    demo = run(["demo"])
    assert demo.returncode == 0, demo.stderr
    assert "mtrr demo: mission trial completed" in demo.stderr  # progress lines off a terminal
    commands = quick_use()
    names = [a[0] for a, _ in commands]
    at = names.index("serve")
    assert names[at : at + 5] == ["serve", "sim", "mission", "mission", "mission"]
    for args, code in commands:
        args = [mosquitto.url if a == README_BROKER else a for a in args]
        if args[0] == "serve":
            background.append(Background(args, clone, env, b"ready on"))
        elif args[0] == "sim":
            background.append(Background(args, clone, env, b"simulating"))
            time.sleep(1.0)  # a first state vector of each vehicle reaches the manager
        else:
            out = run(args)
            assert out.returncode == code, f"{shlex.join(args)}: {out.stdout}\n{out.stderr}"
            assert "Traceback" not in out.stderr
            if args[:2] == ["mission", "start"]:
                assert "already used" not in out.stdout + out.stderr
            if args[:2] == ["mission", "status"]:
                assert "mission trial: ACTIVE" in out.stdout or "mission trial: COMPLETED" in out.stdout
    # The demo's stores and the manager's are apart: both there, the demo's untouched by serve.
    assert (clone / "mtrr-demo" / "graph").is_dir() and (clone / "mtrr-data" / "graph").is_dir()
