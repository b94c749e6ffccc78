"""The mission picture (issue 16, item 5): ``mtrr report map|timeline|timings --chart``.

A fig4 mission is played by scripted vehicles (tracks, progress, completions, an event, a pause), and
the files are checked for what they show: image sizes, non-blank pixels in each vehicle's colour and
the event colour, the expected elements of the self-contained HTML — never just that a file exists."""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from PIL import Image

from mtrr_kg import protocol
from mtrr_kg.cli import main
from mtrr_kg.picture import charts, draw
from mtrr_kg.picture.mission import MissionPicture, gather
from mtrr_kg.store.history import History
from mtrr_kg.testing import manager_rig
from tests.conftest import EXAMPLES

HOSTILE = "</script><script>alert('x')</script>"


@dataclass
class Played:
    history: History
    data: Path


@pytest.fixture(scope="module")
def played(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Played]:
    data = tmp_path_factory.mktemp("picture")
    with manager_rig(data) as rig:
        history, bus, fleet, manager = rig.history, rig.bus, rig.fleet, rig.manager
        assert manager.start_mission(EXAMPLES / "plan-fig4.ttl", EXAMPLES / "fleet.ttl").accepted
        bus.pump()
        for step in range(6):
            for n, codename in enumerate(("NTNU", "PORTO1", "PORTO2")):
                fleet.state(codename, lat=63.440 + 0.001 * step, lon=10.350 + 0.015 * n + 0.001 * step)
            fleet.report("NTNU", "RUNNING")
            fleet.report("PORTO1", "RUNNING")
            fleet.report("PORTO1", "COMPLETED")
            if step == 2:
                manager.pause("fig4")
                bus.pump()
                manager.resume("fig4")
                bus.pump()
        event = {
            "vehicle": "PORTO2",
            "time": protocol.format_time(fleet._clock()),
            "type": "leak",
            "severity": "critical",
            "description": HOSTILE,
            "msg_id": "e1",
        }
        bus.publish(protocol.events_topic("PORTO2"), event)
        bus.pump()
        fleet.report("PORTO2", "FAILED")
        manager.flush_intake()
        manager.persist_timings()
        yield Played(history, data)
        manager.detach()


def _pixels(path: Path) -> Image.Image:
    image = Image.open(path).convert("RGB")
    image.load()
    return image


def _count(image: Image.Image, colour: str, tolerance: int = 30) -> int:
    """Pixels within ``tolerance`` of ``colour`` on every channel."""
    wanted = np.array([int(colour[i : i + 2], 16) for i in (1, 3, 5)])
    pixels = np.asarray(image, dtype=int)
    return int(np.all(np.abs(pixels - wanted) <= tolerance, axis=-1).sum())


def test_gathered_picture(played: Played) -> None:
    picture = gather(played.history, "fig4")
    assert picture.vehicles == ["NTNU", "PORTO1", "PORTO2"]
    assert len(picture.area) == 5 and picture.area[0] == (63.43, 10.33)
    assert all(len(picture.tracks[v]) == 6 for v in picture.vehicles)
    # NTNU plans onboard: its three high-level targets; PORTO1/2 get their eight low-level steps.
    assert [t.number for t in picture.targets if t.vehicle == "NTNU"] == [1, 2, 3]
    porto = [t for t in picture.targets if t.vehicle == "PORTO1"]
    assert [t.number for t in porto] == list(range(1, 9))
    assert (porto[0].lat, porto[0].lon, porto[0].task_type) == (63.44, 10.365, "GOTO_WAYPOINT")
    (event,) = picture.events
    assert event.type == "leak" and event.lat == pytest.approx(63.445) and event.lon == pytest.approx(10.385)
    states = {(s.vehicle, s.state) for s in picture.spans}
    assert {("PORTO1", "COMPLETED"), ("PORTO2", "FAILED"), ("NTNU", "RUNNING")} <= states
    assert len(picture.pauses) == 1 and picture.pauses[0][1] is not None


def test_map_png_shows_area_tracks_targets_and_events(played: Played, tmp_path: Path) -> None:
    out = draw(played.history, "fig4", "map", tmp_path / "map.png")
    image = _pixels(out)
    assert image.size == (1200, 900)
    picture = gather(played.history, "fig4")
    palette = charts.colours(picture)
    for vehicle in picture.vehicles:
        assert _count(image, palette[vehicle]) > 200, vehicle
    assert _count(image, charts.EVENT_COLOUR) > 30
    non_white = int(np.any(np.asarray(image) != 255, axis=-1).sum())
    assert non_white > 0.2 * 1200 * 900  # the shaded operating area fills much of the frame


def test_map_html_is_self_contained_and_escapes_report_text(played: Played, tmp_path: Path) -> None:
    out = draw(played.history, "fig4", "map", tmp_path / "map.html")
    text = out.read_text()
    assert "<script src" not in text and "<link" not in text and "tile.openstreetmap" not in text
    assert ".leaflet-container" in text  # Leaflet's CSS, inlined
    assert "L.map(" in text and "window.L" in text  # Leaflet itself, and the map
    assert HOSTILE not in text and "\\u003c/script>" in text
    data = json.loads(
        re.search(r'<script id="mission-data" type="application/json">(.*?)</script>', text, re.S).group(1)  # type: ignore[union-attr]
    )
    assert [v["name"] for v in data["vehicles"]] == ["NTNU", "PORTO1", "PORTO2"]
    assert len(data["targets"]) == 3 + 8 + 8
    assert all(len(track) == 6 for track in data["tracks"].values())
    assert data["events"][0]["description"] == HOSTILE  # the text is kept, as data


def test_timeline_png_and_html(played: Played, tmp_path: Path) -> None:
    png = _pixels(draw(played.history, "fig4", "timeline", tmp_path / "timeline.png"))
    assert png.size == (1200, int(100 * (1.6 + 0.9 * 3)))
    palette = charts.colours(gather(played.history, "fig4"))
    for vehicle in ("NTNU", "PORTO1"):
        assert _count(png, palette[vehicle]) > 100, vehicle
    assert _count(png, "#cccccc", tolerance=8) > 20  # the pause
    html = draw(played.history, "fig4", "timeline", tmp_path / "timeline.html").read_text()
    assert html.count("<svg") == 1 and "<?xml" not in html
    for vehicle in ("NTNU", "PORTO1", "PORTO2"):
        assert vehicle in html


def test_timings_chart(played: Played, tmp_path: Path) -> None:
    code = CliRunner().invoke(
        main,
        ["report", "timings", "fig4", "--data", str(played.data), "--chart", str(tmp_path / "t.png")],
    )
    assert code.exit_code == 0, code.output
    image = _pixels(tmp_path / "t.png")
    assert image.size[0] == 1200 and image.size[1] >= 320
    assert _count(image, "#4a6785", tolerance=10) > 1000  # the bars


def test_cli_map_and_errors(played: Played, tmp_path: Path) -> None:
    runner = CliRunner()
    ok = runner.invoke(
        main, ["report", "map", "fig4", "--data", str(played.data), "--out", str(tmp_path / "m.svg")]
    )
    assert ok.exit_code == 0 and (tmp_path / "m.svg").read_text().count("<svg") == 1
    bad = runner.invoke(
        main, ["report", "map", "fig4", "--data", str(played.data), "--out", str(tmp_path / "m.txt")]
    )
    assert bad.exit_code == 2 and "written as .png, .svg, .html" in bad.output
    assert not (tmp_path / "m.txt").exists()
    unknown = runner.invoke(
        main, ["report", "timeline", "nope", "--data", str(played.data), "--out", str(tmp_path / "t.png")]
    )
    assert unknown.exit_code == 2 and "no mission 'nope'" in unknown.output
    assert not list(tmp_path.glob(".*.partial"))


def test_an_empty_mission_picture_still_draws(tmp_path: Path) -> None:
    figure = charts.map_figure(MissionPicture("empty", "ACTIVE", []))
    figure.savefig(tmp_path / "e.png")
    assert _pixels(tmp_path / "e.png").size == (1200, 900)


@pytest.mark.parametrize("text", ["leak$", "cost $5 and $10", r"$\frac{$"])
def test_report_text_with_dollars_is_drawn_as_written(tmp_path: Path, text: str) -> None:
    """Regression: a ``$`` in an event type or a codename started matplotlib's math mode, and an
    unbalanced one made the whole drawing fail."""
    from datetime import UTC, datetime

    from mtrr_kg.picture.mission import Event, Span

    when = datetime(2026, 3, 1, tzinfo=UTC)
    picture = MissionPicture("m$1", "ACTIVE", [f"V{text}"])
    picture.tracks[f"V{text}"] = [(when, 63.44, 10.35)]
    picture.events.append(Event(f"V{text}", when, text, "info", "", 63.44, 10.35))
    picture.spans.append(Span(f"V{text}", "urn:x:a", text, "RUNNING", when, None))
    picture.changes.append((when, text))
    charts.map_figure(picture).savefig(tmp_path / "m.png")
    charts.timeline_figure(picture).savefig(tmp_path / "t.png")
    assert _pixels(tmp_path / "m.png").size == (1200, 900)


def test_html_map_draws_in_a_real_browser_offline(played: Played, tmp_path: Path) -> None:
    """The self-contained map opened from disk by headless Chromium: no script error, and Leaflet
    drew the area, the three tracks, every numbered target and the event."""
    import shutil

    from tests.conftest import unavailable

    if shutil.which("chromium") is None or shutil.which("chromedriver") is None:
        unavailable("Chromium and chromedriver are not installed (Debian: apt-get install chromium-driver)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    out = draw(played.history, "fig4", "map", tmp_path / "map.html")
    options = webdriver.ChromeOptions()
    flags: tuple[str, ...] = ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1200,900")
    # The page needs no network, and the browser gets none: no background services, and every
    # request that is not to loopback goes to a proxy that is not there.
    flags += ("--disable-background-networking", "--disable-component-update", "--disable-sync")
    flags += ("--no-pings", "--disable-domain-reliability", "--proxy-server=http://127.0.0.1:9")
    for flag in flags:
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(shutil.which("chromedriver")), options=options)
    try:
        driver.get(out.as_uri())
        paths = driver.execute_script("return document.querySelectorAll('path.leaflet-interactive').length")
        badges = driver.execute_script(
            "return [...document.querySelectorAll('.target span')].map(e => e.textContent)"
        )
        errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]  # type: ignore[no-untyped-call]
    finally:
        driver.quit()
    assert errors == []
    # 1 area + 3 tracks + 3 last positions + 1 event
    assert paths == 8
    assert sorted(badges, key=int) == sorted(
        [str(n) for n in (1, 2, 3)] + [str(n) for n in range(1, 9)] * 2, key=int
    )
