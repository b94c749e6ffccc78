"""Self-contained HTML pictures of a mission: one file, no network.

The map inlines Leaflet's JavaScript and CSS from the installed ``xstatic-leaflet`` package (no CDN, no
tile server: the map draws the area, tracks, targets and events on a plain background, with a scale,
so it opens offline and never tells a third party where the vehicles were). The timeline inlines the
SVG that :func:`mtrr_kg.picture.charts.timeline_figure` draws.

Everything shown comes from vehicles' reports — untrusted text: the data travels as JSON with ``<``
escaped (it cannot close the script element) and the page sets it with ``textContent``-safe escaping.
"""

from __future__ import annotations

import html
import io
import json
from functools import cache
from pathlib import Path

from mtrr_kg.picture.charts import EVENT_COLOUR, colours, timeline_figure
from mtrr_kg.picture.mission import MissionPicture

__all__ = ["map_html", "timeline_html"]


@cache
def _leaflet() -> tuple[str, str]:
    import xstatic.pkg.leaflet as leaflet

    base = Path(leaflet.BASE_DIR)
    return (base / "leaflet.js").read_text(encoding="utf-8"), (base / "leaflet.css").read_text(
        encoding="utf-8"
    )


def _json(value: object) -> str:
    # "<" as \u003c: no "</script>" (or "<!--") can come out of a codename or an event description.
    return (
        json.dumps(value, ensure_ascii=False)
        .replace("<", "\\u003c")
        .replace("\u2028", "\\u2028")
        .replace("\u2029", "\\u2029")
    )


_MAP_SCRIPT = """
const data = JSON.parse(document.getElementById("mission-data").textContent);
const ESCAPES = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"};
const esc = (s) => String(s).replace(/[&<>"']/g, (c) => ESCAPES[c]);
const map = L.map("map", {zoomSnap: 0.25});
L.control.scale({imperial: false}).addTo(map);
const layers = [];
if (data.area.length) {
  const style = {color: "#4a6785", dashArray: "6 4", weight: 1.5, fillOpacity: 0.08};
  layers.push(L.polygon(data.area, style).addTo(map));
}
for (const v of data.vehicles) {
  const track = data.tracks[v.name] || [];
  if (track.length) {
    layers.push(L.polyline(track, {color: v.colour, weight: 3}).bindTooltip(esc(v.name)).addTo(map));
    L.circleMarker(track[track.length - 1], {radius: 6, color: v.colour, fillOpacity: 1})
      .bindTooltip(esc(v.name) + " (last position)").addTo(map);
  }
  for (const t of data.targets.filter((t) => t.vehicle === v.name)) {
    const badge = '<span style="border-color:' + v.colour + ";color:" + v.colour + '">'
      + t.number + "</span>";
    const icon = L.divIcon({className: "target", html: badge, iconSize: [22, 22]});
    layers.push(L.marker([t.lat, t.lon], {icon})
      .bindTooltip(esc(v.name) + " #" + t.number + " " + esc(t.type)).addTo(map));
  }
}
for (const e of data.events) {
  if (e.lat === null) continue;
  const text = esc(e.vehicle) + ": " + esc(e.type) + " (" + esc(e.severity) + ") "
    + esc(e.description) + " " + esc(e.time);
  layers.push(L.circleMarker([e.lat, e.lon], {radius: 8, color: "EVENT", fillOpacity: 0.8})
    .bindTooltip(text).addTo(map));
}
const group = L.featureGroup(layers);
if (layers.length) { map.fitBounds(group.getBounds().pad(0.1)); } else { map.setView([0, 0], 2); }
"""


def map_html(picture: MissionPicture) -> str:
    """The map of ``picture`` as one HTML document (Leaflet inlined)."""
    script, css = _leaflet()
    palette = colours(picture)
    data = {
        "mission": picture.mission_id,
        "area": [[lat, lon] for lat, lon in picture.area],
        "vehicles": [{"name": v, "colour": palette[v]} for v in picture.vehicles],
        "tracks": {v: [[lat, lon] for _, lat, lon in track] for v, track in picture.tracks.items()},
        "targets": [
            {"vehicle": t.vehicle, "number": t.number, "lat": t.lat, "lon": t.lon, "type": t.task_type}
            for t in picture.targets
        ],
        "events": [
            {
                "vehicle": e.vehicle,
                "type": e.type,
                "severity": e.severity,
                "description": e.description,
                "time": e.time.isoformat(),
                "lat": e.lat,
                "lon": e.lon,
            }
            for e in picture.events
        ],
    }
    legend = "".join(
        f'<li><span class="swatch" style="background:{palette[v]}"></span>{html.escape(v)}</li>'
        for v in picture.vehicles
    )
    events = f'<li><span class="swatch" style="background:{EVENT_COLOUR}"></span>events</li>'
    title = html.escape(f"Mission {picture.mission_id} ({picture.state})")
    return f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>{css}</style>
<style>
body {{ margin: 0; font-family: sans-serif; }}
#map {{ position: absolute; top: 0; bottom: 0; left: 0; right: 0; background: #eef3f7; }}
#legend {{ position: absolute; top: 10px; right: 10px; z-index: 1000; background: white; padding: 8px 12px;
  border-radius: 4px; box-shadow: 0 1px 4px rgba(0,0,0,.3); font-size: 13px; }}
#legend ul {{ list-style: none; margin: 4px 0 0; padding: 0; }}
.swatch {{ display: inline-block; width: 12px; height: 12px; margin-right: 6px; border-radius: 2px; }}
.target span {{ display: block; width: 18px; height: 18px; border: 2px solid; border-radius: 50%;
  background: white; font: bold 11px/18px sans-serif; text-align: center; }}
</style>
</head>
<body>
<div id="map"></div>
<div id="legend"><strong>{title}</strong><ul>{legend}{events}</ul></div>
<script id="mission-data" type="application/json">{_json(data)}</script>
<script>{script}</script>
<script>{_MAP_SCRIPT.replace('"EVENT"', json.dumps(EVENT_COLOUR))}</script>
</body>
</html>
"""


def timeline_html(picture: MissionPicture) -> str:
    """The timeline of ``picture`` as one HTML document (the chart inlined as SVG)."""
    buffer = io.StringIO()
    timeline_figure(picture).savefig(buffer, format="svg")
    svg = buffer.getvalue()
    svg = svg[svg.find("<svg") :]  # drop the XML prolog and DOCTYPE: the SVG sits inside HTML
    title = html.escape(f"Mission {picture.mission_id} ({picture.state}): timeline")
    return f"""<!DOCTYPE html>
<html lang="en">
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{ font-family: sans-serif; margin: 16px; }} svg {{ max-width: 100%; height: auto; }}</style>
</head>
<body>
<h1>{title}</h1>
{svg}
</body>
</html>
"""
