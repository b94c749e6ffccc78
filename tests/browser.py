"""Helpers for the console's browser tests and benchmark: a real ``mtrr serve`` with its HTTP server
on a private Mosquitto, the simulator, and headless Chromium from Debian driven by Selenium.

Chromium runs with a fresh profile and every background service off, and logs its network traffic
(the performance log), so a test can prove the page reached nothing but 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from tests.conftest import REPO, unavailable
from tests.mosquitto import Broker

MTRR = [sys.executable, "-m", "mtrr_kg"]
CHROME_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-dev-shm-usage",
    "--window-size=1400,900",
)


def env(data: Path, **extra: str) -> dict[str, str]:
    out = {k: v for k, v in os.environ.items() if not k.startswith("MTRR_")}
    out["MTRR_DATA"] = str(data)
    out["PYTHONPATH"] = str(REPO)
    out.update(extra)
    return out


def wait_for(predicate: Callable[[], Any], timeout: float, what: str, every: float = 0.1) -> Any:
    """Poll ``predicate`` until it returns something truthy; AssertionError naming ``what`` after
    ``timeout`` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:g} s waiting for {what}")
        time.sleep(every)


class ServeProcess:
    """``mtrr serve`` with HTTP on ``http`` (HOST:PORT), until :meth:`stop`."""

    def __init__(self, broker: Broker, data: Path, http: str, *extra: str) -> None:
        self.broker, self.data, self.http = broker, data, http
        data.mkdir(parents=True, exist_ok=True)
        self.log = data / "serve.log"
        start = self.log.stat().st_size if self.log.exists() else 0  # a restart appends to the log
        self.proc = subprocess.Popen(
            [*MTRR, "serve", "--broker", broker.url, "--client-id", f"mtrr-console-{os.getpid()}",
             "--http", http, *extra],
            env=env(data),
            stdout=subprocess.DEVNULL,
            stderr=self.log.open("ab"),
        )  # fmt: skip
        wait_for(
            lambda: self.proc.poll() is not None or b"ready on" in self.log.read_bytes()[start:], 60, "serve"
        )
        if self.proc.poll() is not None:
            raise AssertionError(f"mtrr serve did not start:\n{self.log.read_text()}")
        self.url = (data / "http.url").read_text().strip()

    def stop(self) -> int:
        self.proc.send_signal(signal.SIGTERM)
        try:
            return self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


class SimProcess:
    """``mtrr sim`` of the example fleet on ``broker``."""

    def __init__(self, broker: Broker, folder: Path, fleet: Path, *extra: str) -> None:
        folder.mkdir(parents=True, exist_ok=True)
        self.log = folder / "sim.log"
        self.proc = subprocess.Popen(
            [*MTRR, "sim", "--fleet", str(fleet), "--broker", broker.url, "--quiet", *extra],
            env=env(folder),
            stdout=subprocess.DEVNULL,
            stderr=self.log.open("wb"),
        )
        wait_for(lambda: b"simulating" in self.log.read_bytes() or self.proc.poll() is not None, 60, "sim")
        if self.proc.poll() is not None:
            raise AssertionError(f"mtrr sim did not start:\n{self.log.read_text()}")

    def stop(self) -> None:
        self.proc.send_signal(signal.SIGINT)
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def chrome_paths() -> tuple[str, str]:
    """Debian's chromium and chromium-driver (a browser that downloads itself is not used here)."""
    browser = shutil.which("chromium")
    driver = shutil.which("chromedriver")
    if browser is None or driver is None:
        unavailable("chromium and chromium-driver (Debian packages) are not installed")
    return browser, driver


@contextmanager
def chrome() -> Iterator[Any]:
    """A headless Chromium (Selenium WebDriver) with its performance log on; quit at the end."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    browser, driver = chrome_paths()
    profile = tempfile.mkdtemp(prefix="mtrr-chrome-")
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for flag in CHROME_FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={profile}")
    options.set_capability("goog:loggingPrefs", {"performance": "ALL", "browser": "ALL"})
    web = webdriver.Chrome(service=Service(driver), options=options)
    try:
        # Chromium opens its own new-tab page (chrome:// URLs, not network): leave it, forget its log.
        web.get("about:blank")
        web.get_log("performance")  # type: ignore[no-untyped-call]  # selenium leaves it untyped
        yield web
    finally:
        web.quit()
        shutil.rmtree(profile, ignore_errors=True)


def requested_urls(web: Any) -> list[str]:
    """Every URL the browser asked for since the last call (from its performance log)."""
    urls = []
    for entry in web.get_log("performance"):
        message = json.loads(entry["message"])["message"]
        if message.get("method") == "Network.requestWillBeSent":
            urls.append(message["params"]["request"]["url"])
    return urls


def outside_loopback(urls: list[str]) -> list[str]:
    """The URLs that would leave the machine (anything but 127.0.0.1, data: and blob: URLs)."""
    out = []
    for url in urls:
        parts = urlsplit(url)
        if parts.scheme in ("data", "blob", "about"):
            continue
        if parts.hostname != "127.0.0.1":
            out.append(url)
    return out


def console_stats(web: Any) -> dict[str, Any]:
    stats: dict[str, Any] = web.execute_script("return window.mtrrConsole && window.mtrrConsole.stats")
    return stats or {}


def marker_positions(web: Any) -> dict[str, tuple[float, float]]:
    """codename → (lat, lon) of every vehicle marker on the map, as the page drew them."""
    rows = web.execute_script(
        "return [...document.querySelectorAll('.vehicle-icon[data-vehicle]')]"
        ".map(e => [e.dataset.vehicle, +e.dataset.lat, +e.dataset.lon])"
    )
    return {str(c): (float(lat), float(lon)) for c, lat, lon in rows}


def login(web: Any, token: str) -> None:
    from selenium.webdriver.common.by import By

    web.find_element(By.ID, "token").send_keys(token)
    web.find_element(By.CSS_SELECTOR, "#login button").click()
    wait_for(lambda: "operator:" in web.find_element(By.ID, "who").text, 10, "the login")


def write_tokens(path: Path, tokens: dict[str, str]) -> Path:
    path.write_text("".join(f"{name}:{token}\n" for name, token in tokens.items()))
    return path
