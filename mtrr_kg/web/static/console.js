/* The operator console's page (docs/console.md). Everything it loads comes from this server.
 *
 * State arrives on one Server-Sent Events stream (/console/api/events): a "snapshot" replaces the
 * whole view; every other event (vehicle, fleet, mission, alert, ack, command) changes one part of it.
 * Event ids are EPOCH:SEQ; within one epoch they must follow each other (seq + 1) — window.mtrrConsole
 * .stats counts any gap or duplicate, which the browser tests require to stay at zero.
 * Text from vehicles and plans is only ever set as textContent, never parsed as HTML.
 */
"use strict";
(function () {
  const config = JSON.parse(document.body.dataset.config || "{}");
  const stats = { events: 0, snapshots: 0, gaps: 0, duplicates: 0, epoch: null, seq: 0, reconnects: 0 };
  const latencies = []; // ms from a state vector's time to the frame that drew it (benchmarks)
  const view = { fleet: new Map(), positions: new Map(), missions: new Map(), alerts: [], trails: new Map() };
  let session = { operator: null, csrf: null, tokens: !!config.tokens };
  let selected = null;
  const TRAIL_POINTS = 600; // as the server keeps (ConsoleState.trail_points)

  // ------------------------------------------------------------------ helpers
  function el(tag, attrs, ...children) {
    const node = document.createElement(tag);
    for (const [key, value] of Object.entries(attrs || {})) {
      if (value === null || value === undefined || value === false) continue;
      if (key === "class") node.className = value;
      else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
      else node.setAttribute(key, value === true ? "" : String(value));
    }
    for (const child of children.flat()) {
      if (child === null || child === undefined) continue;
      node.append(child instanceof Node ? child : document.createTextNode(String(child)));
    }
    return node;
  }
  const $ = (id) => document.getElementById(id);
  const fmt = (v, digits, unit) => (v === null || v === undefined ? "–" : Number(v).toFixed(digits) + (unit || ""));
  function age(iso) {
    if (!iso) return "never";
    const s = Math.max(0, (Date.now() - Date.parse(iso)) / 1000);
    return s < 90 ? s.toFixed(0) + " s" : s < 5400 ? (s / 60).toFixed(0) + " min" : (s / 3600).toFixed(1) + " h";
  }
  function describe(alert) {
    const d = alert.detail || {};
    const parts = [alert.kind.replace(/_/g, " ")];
    if (alert.mission) parts.push("mission " + alert.mission);
    if (alert.vehicle) parts.push(alert.vehicle);
    const said = d.description || d.reason || d.why || (d.class ? d.class : null) || (d.task ? d.task.split(/[#/]/).pop() : null);
    if (said) parts.push("— " + (Array.isArray(said) ? said.join("; ") : said));
    if (Array.isArray(d.reasons)) parts.push("— " + d.reasons.join("; "));
    return parts.join(" ");
  }

  // ------------------------------------------------------------------ map
  const map = L.map("map", { zoomControl: true, zoomSnap: 0.25, attributionControl: !!config.tiles });
  if (config.tiles) L.tileLayer(config.tiles, { maxZoom: 19 }).addTo(map);
  map.setView([0, 0], 2);
  const areaLayer = L.layerGroup().addTo(map);
  const targetLayer = L.layerGroup().addTo(map);
  const trailLayer = L.layerGroup().addTo(map);
  const vehicleLayer = L.layerGroup().addTo(map);
  const markers = new Map();
  const trails = new Map();
  const fitted = { area: false, vehicles: false };
  const COLORS = { available: "#2e7d32", stale: "#ef6c00", unreachable: "#c62828", unknown: "#607d8b" };

  function availability(codename) {
    const row = view.fleet.get(codename);
    return row ? row.availability : "unknown";
  }
  function icon(codename, heading) {
    const color = COLORS[availability(codename)] || COLORS.unknown;
    const svg =
      `<svg class="arrow" viewBox="0 0 20 20" style="transform: rotate(${Number(heading) || 0}deg)">` +
      `<path d="M10 1 L17 18 L10 14 L3 18 Z" fill="${color}" stroke="#000" stroke-width="1"/></svg>`;
    const label = el("span", { class: "name" }, codename).outerHTML; // escaped by the DOM
    return L.divIcon({ className: "vehicle-icon", html: svg + label, iconSize: [18, 18], iconAnchor: [9, 9] });
  }
  function drawVehicle(pos, full) {
    // A position update moves the marker and turns its arrow in place; the icon is rebuilt only when
    // the vehicle appears or its availability (colour) changes, so 100 vehicles at 1 Hz stay cheap.
    const latlng = [pos.lat, pos.lon];
    const colour = availability(pos.vehicle);
    let marker = markers.get(pos.vehicle);
    if (!marker) {
      marker = L.marker(latlng, { icon: icon(pos.vehicle, pos.heading), keyboard: false, title: pos.vehicle });
      marker.on("click", () => select(pos.vehicle, true));
      marker.addTo(vehicleLayer);
      marker.colour = colour;
      markers.set(pos.vehicle, marker);
    } else {
      marker.setLatLng(latlng);
      if (marker.colour !== colour) {
        marker.setIcon(icon(pos.vehicle, pos.heading));
        marker.colour = colour;
      }
    }
    const node = marker.getElement();
    if (node) {
      const arrow = node.querySelector("svg");
      if (arrow) arrow.style.transform = `rotate(${Number(pos.heading) || 0}deg)`;
      node.dataset.vehicle = pos.vehicle;
      node.dataset.lat = pos.lat;
      node.dataset.lon = pos.lon;
    }
    let line = trails.get(pos.vehicle);
    if (!line || full) {
      if (line) line.remove();
      line = L.polyline(view.trails.get(pos.vehicle) || [], { color: "#37474f", weight: 2, opacity: 0.6 }).addTo(trailLayer);
      trails.set(pos.vehicle, line);
    } else {
      line.addLatLng(latlng);
      const points = line.getLatLngs();
      if (points.length > TRAIL_POINTS + 100) line.setLatLngs(points.slice(-TRAIL_POINTS));
    }
  }
  function drawMissionsOnMap() {
    areaLayer.clearLayers();
    targetLayer.clearLayers();
    const bounds = [];
    for (const m of view.missions.values()) {
      const active = m.state === "ACTIVE" || m.state === "PAUSED";
      if (m.area) {
        const layer = L.geoJSON(m.area, { style: { color: active ? "#1565c0" : "#90a4ae", weight: 2, fillOpacity: 0.05 } });
        // Leaflet puts a string tooltip in as HTML: give it an element holding text (ids come from plans).
        layer.bindTooltip(el("span", {}, "mission " + m.mission + " (" + m.state + ")"));
        layer.addTo(areaLayer);
        if (active) bounds.push(layer.getBounds());
      }
      if (!active) continue;
      for (const v of m.vehicles) {
        for (const t of v.tasks) {
          if (!t.target || t.target.type !== "Point") continue;
          const [lon, lat] = t.target.coordinates;
          const color = t.place === "current" ? "#2e7d32" : t.place === "done" ? "#90a4ae" : "#1565c0";
          L.circleMarker([lat, lon], { radius: t.place === "current" ? 6 : 4, color, weight: 2, fillOpacity: 0.3 })
            .bindTooltip(el("span", {}, v.vehicle + ": " + t.label + " (" + t.place + ")"))
            .addTo(targetLayer);
        }
      }
    }
    // Fit the view once to the active missions' areas; until there is one, to the vehicles (not
    // closer than a few kilometres across, so four vehicles at one spot do not fill the screen).
    if (!fitted.area) {
      let b = null;
      for (const x of bounds) b = b ? b.extend(x) : L.latLngBounds(x.getSouthWest(), x.getNorthEast());
      if (b && b.isValid()) {
        map.fitBounds(b, { padding: [24, 24] });
        fitted.area = true;
      } else if (!fitted.vehicles && view.positions.size) {
        map.fitBounds(L.latLngBounds([...view.positions.values()].map((p) => [p.lat, p.lon])), { padding: [24, 24], maxZoom: 13 });
        fitted.vehicles = true;
      }
    }
  }

  // ------------------------------------------------------------------ panels
  function currentTask(codename) {
    for (const m of view.missions.values()) {
      if (m.state !== "ACTIVE" && m.state !== "PAUSED") continue;
      for (const v of m.vehicles) if (v.vehicle === codename && v.plan === "ACTIVE") return [m.mission, v.current];
    }
    return [null, null];
  }
  function renderFleet() {
    const body = $("fleet").tBodies[0];
    const names = new Set([...view.fleet.keys(), ...view.positions.keys()]);
    const rows = [...names].sort().map((c) => {
      const f = view.fleet.get(c) || { codename: c, availability: "unknown" };
      const p = view.positions.get(c) || {};
      const [mission, task] = currentTask(c);
      return el(
        "tr",
        { class: f.availability, "data-vehicle": c, onclick: () => select(c, true) },
        el("td", {}, c),
        el("td", {}, f.type || "–"),
        el("td", {}, f.level || "–"),
        el("td", {}, fmt(p.battery, 0, " %")),
        el("td", {}, fmt(p.depth, 1, " m")),
        el("td", {}, fmt(p.speed, 1, " m/s")),
        el("td", { class: "age" }, age(p.time || f.last_seen)),
        el("td", { class: "availability" }, f.availability),
        el("td", {}, mission ? mission + " / " + (task || "–") : f.mission || "–")
      );
    });
    body.replaceChildren(...rows);
  }
  function button(label, action, attrs) {
    return el("button", { type: "button", disabled: !session.operator, title: session.operator ? null : "log in to command", ...(attrs || {}), onclick: action }, label);
  }
  function span(ms) {
    const s = Math.max(0, ms / 1000);
    return s < 90 ? s.toFixed(0) + " s" : s < 5400 ? (s / 60).toFixed(0) + " min" : (s / 3600).toFixed(1) + " h";
  }
  function timings(m) {
    const t = m.timings || {};
    if (!t.started) return "";
    const start = Date.parse(t.started);
    const end = t.ended ? Date.parse(t.ended) : Date.now();
    return `started ${t.started.slice(11, 19)} UTC, ` + (t.ended ? `ended ${t.ended.slice(11, 19)}, took ` : "running for ") + span(end - start);
  }
  function renderMissions() {
    const box = $("missions");
    const list = [...view.missions.values()].sort((a, b) => a.mission.localeCompare(b.mission));
    if (!list.length) return box.replaceChildren(el("p", { class: "empty" }, "no mission"));
    box.replaceChildren(
      ...list.map((m) => {
        const active = m.state === "ACTIVE" || m.state === "PAUSED";
        const done = m.vehicles.reduce((n, v) => n + v.done, 0);
        const total = m.vehicles.reduce((n, v) => n + v.total, 0);
        const buttons = el(
          "span",
          { class: "buttons" },
          m.state === "ACTIVE" ? button("Pause", () => ask("Pause mission " + m.mission + "?", { command: "pause", mission: m.mission }), { "data-command": "pause" }) : null,
          m.state === "PAUSED" ? button("Resume", () => ask("Resume mission " + m.mission + "?", { command: "resume", mission: m.mission }), { "data-command": "resume" }) : null,
          active ? button("Abort", () => ask("Abort the whole mission " + m.mission + "? Every vehicle stops.", { command: "abort", mission: m.mission }), { "data-command": "abort" }) : null
        );
        const vehicles = m.vehicles.map((v) =>
          el(
            "div",
            { class: "vehicle", "data-vehicle": v.vehicle },
            el("div", {}, el("b", {}, v.vehicle), ` (${v.level}) — ${v.plan}, ${v.done}/${v.total} done `,
              active && v.plan === "ACTIVE" ? button("Abort vehicle", () => ask(`Abort the plan of ${v.vehicle} in ${m.mission}?`, { command: "abort", mission: m.mission, vehicle: v.vehicle })) : null),
            el(
              "ol",
              { class: "tasks" },
              v.tasks.map((t) =>
                el(
                  "li",
                  { class: "place-" + t.place + (t.copy_of ? " copy" : ""), "data-task": t.label, "data-state": t.state, title: `${t.type || ""} ${t.state}` + (t.since ? " since " + t.since.slice(11, 19) : "") + (t.copy_of ? ", copy of " + t.copy_of : "") + (t.depends_on.length ? ", waits for " + t.depends_on.join(", ") : "") },
                  t.label + " " + t.state
                )
              )
            )
          )
        );
        const proposals = (m.proposals || []).map((p) =>
          el(
            "div",
            { class: "proposal", "data-proposal": p.vehicle },
            el("div", {}, `Work of ${p.vehicle} (${p.actions.join(", ")}): ${p.reason}`),
            el(
              "div",
              {},
              button("Accept", () => ask(`Reassign the work of ${p.vehicle} to the proposed vehicle?`, { command: "reassign", mission: m.mission, vehicle: p.vehicle })),
              " ",
              ...(p.candidates || []).map((c) =>
                button("To " + c.vehicle + (c.free ? "" : " (busy)"), () => ask(`Reassign the work of ${p.vehicle} to ${c.vehicle}?`, { command: "reassign", mission: m.mission, vehicle: p.vehicle, to: c.vehicle }))
              ),
              " ",
              button("Decline", () => ask(`Decline the reassignment of ${p.vehicle}'s work?`, { command: "reassign", mission: m.mission, vehicle: p.vehicle, decline: true }))
            )
          )
        );
        return el(
          "div",
          { class: "mission", "data-mission": m.mission, "data-state": m.state },
          el("h3", {}, "Mission " + m.mission, el("span", { class: "badge state-" + m.state }, m.state), ` ${done}/${total} tasks, ${m.mode} mode` + (m.changes ? `, ${m.changes} plan changes` : ""), buttons),
          el("div", { class: "timings" }, timings(m)),
          proposals,
          vehicles
        );
      })
    );
  }
  function renderBanner() {
    const open = view.alerts.filter((a) => a.severity !== "info" && !a.acknowledged).slice(-5);
    $("banner").replaceChildren(
      ...open.map((a) =>
        el("div", { class: "alert " + a.severity, "data-alert": a.id }, el("span", { class: "text" }, a.time.slice(11, 19) + " " + describe(a)),
          button("Acknowledge", () => ask("Acknowledge: " + describe(a) + "?", { command: "acknowledge", alert: a.id })))
      )
    );
  }
  function addNote(a) {
    const li = el("li", { class: a.severity, "data-kind": a.kind }, a.time.slice(11, 19) + " " + describe(a) + (a.acknowledged ? " ✓ " + a.acknowledged : ""));
    const notes = $("notes");
    notes.prepend(li);
    while (notes.children.length > 200) notes.lastChild.remove();
  }
  function addAudit(c) {
    const li = el("li", { class: c.ok ? "ok" : "refused" }, `${c.time.slice(11, 19)} ${c.operator} (${c.via}) ${c.command}${c.mission ? " " + c.mission : ""}${c.vehicle ? " " + c.vehicle : ""}: ${c.ok ? "" : "refused — "}${c.result}`);
    const list = $("audit");
    list.prepend(li);
    while (list.children.length > 200) list.lastChild.remove();
  }
  function select(codename, centre) {
    selected = codename;
    const panel = $("vehicle-panel");
    const p = view.positions.get(codename);
    if (centre && p) map.setView([p.lat, p.lon], Math.max(map.getZoom(), 14));
    const f = view.fleet.get(codename) || {};
    const [mission, task] = currentTask(codename);
    panel.hidden = false;
    panel.replaceChildren(
      el("h3", {}, codename + " ", el("button", { type: "button", onclick: () => { panel.hidden = true; selected = null; } }, "×")),
      el("div", {}, `${f.type || "?"}, ${f.level || "?"} level, ${f.availability || "unknown"}`),
      el("div", {}, p ? `lat ${p.lat.toFixed(5)} lon ${p.lon.toFixed(5)}, heading ${fmt(p.heading, 0, "°")}` : "no position yet"),
      el("div", {}, p ? `depth ${fmt(p.depth, 1, " m")}, speed ${fmt(p.speed, 1, " m/s")}, battery ${fmt(p.battery, 0, " %")}` : ""),
      el("div", {}, "last heard " + age(p ? p.time : f.last_seen)),
      el("div", {}, mission ? `mission ${mission}, task ${task || "–"}` : "no active mission")
    );
  }

  // ------------------------------------------------------------------ state from events
  let dirty = { fleet: false, missions: false, banner: false };
  let frame = 0;
  function schedule(parts) {
    Object.assign(dirty, parts);
    if (!frame) frame = requestAnimationFrame(render);
  }
  const drawn = []; // vector times waiting for the next frame (latency measurement)
  function render() {
    frame = 0;
    if (dirty.missions) { renderMissions(); drawMissionsOnMap(); }
    if (dirty.fleet || dirty.missions) renderFleet();
    if (dirty.banner) renderBanner();
    if (selected) select(selected, false);
    dirty = { fleet: false, missions: false, banner: false };
    const now = Date.now();
    for (const t of drawn) latencies.push(now - t * 1000);
    drawn.length = 0;
    if (latencies.length > 20000) latencies.splice(0, latencies.length - 20000);
  }
  function applySnapshot(s) {
    view.fleet = new Map(s.fleet.map((r) => [r.codename, r]));
    view.positions = new Map(s.positions.map((p) => [p.vehicle, p]));
    view.trails = new Map(Object.entries(s.trails));
    view.missions = new Map(s.missions.map((m) => [m.mission, m]));
    view.alerts = s.alerts.slice();
    vehicleLayer.clearLayers(); trailLayer.clearLayers(); markers.clear(); trails.clear();
    for (const p of view.positions.values()) drawVehicle(p, true);
    $("notes").replaceChildren();
    for (const a of view.alerts) addNote(a);
    schedule({ fleet: true, missions: true, banner: true });
  }
  function applyEvent(type, data) {
    switch (type) {
      case "vehicle":
        // The fleet table's figures follow once a second (its timer); the map follows at once.
        view.positions.set(data.vehicle, data);
        drawVehicle(data, false);
        drawn.push(data.t);
        schedule({});
        break;
      case "fleet":
        view.fleet = new Map(data.vehicles.map((r) => [r.codename, r]));
        for (const [codename, marker] of markers) {
          const p = view.positions.get(codename);
          if (p && marker.colour !== availability(codename)) {
            marker.setIcon(icon(codename, p.heading));
            marker.colour = availability(codename);
            const node = marker.getElement();
            if (node) Object.assign(node.dataset, { vehicle: codename, lat: p.lat, lon: p.lon });
          }
        }
        schedule({ fleet: true });
        break;
      case "mission":
        view.missions.set(data.mission, data);
        schedule({ missions: true });
        break;
      case "alert":
        view.alerts.push(data);
        if (view.alerts.length > 500) view.alerts.shift();
        addNote(data);
        schedule({ banner: data.severity !== "info" });
        break;
      case "ack": {
        const a = view.alerts.find((x) => x.id === data.id);
        if (a) a.acknowledged = data.by;
        schedule({ banner: true });
        break;
      }
      case "command":
        addAudit(data);
        break;
    }
  }
  function onMessage(type, ev) {
    const [epoch, seqText] = (ev.lastEventId || ":").split(":");
    const seq = Number(seqText);
    const data = JSON.parse(ev.data);
    stats.events += 1;
    if (type === "snapshot") {
      stats.snapshots += 1;
      stats.epoch = epoch;
      stats.seq = seq;
      applySnapshot(data);
      return;
    }
    if (epoch === stats.epoch) {
      if (seq <= stats.seq) { stats.duplicates += 1; return; }
      if (seq !== stats.seq + 1) stats.gaps += 1;
    } else stats.gaps += 1; // an event of another run without its snapshot: never expected
    stats.epoch = epoch;
    stats.seq = seq;
    applyEvent(type, data);
  }

  // ------------------------------------------------------------------ the push stream
  let source = null;
  function connect() {
    source = new EventSource("/console/api/events");
    source.onopen = () => { $("link").textContent = "live"; $("link").className = "link up"; };
    source.onerror = () => {
      $("link").textContent = "reconnecting…"; $("link").className = "link down";
      stats.reconnects += 1;
      // The browser reconnects by itself with Last-Event-ID; if it gave up (server answered an
      // error), start a new stream that names the last event seen.
      if (source.readyState === EventSource.CLOSED) {
        setTimeout(() => {
          source = new EventSource("/console/api/events?last=" + encodeURIComponent(stats.epoch + ":" + stats.seq));
          wire(source);
        }, 1000);
      }
    };
    wire(source);
  }
  function wire(s) {
    for (const type of ["snapshot", "vehicle", "fleet", "mission", "alert", "ack", "command"]) {
      s.addEventListener(type, (ev) => onMessage(type, ev));
    }
    if (s !== source) { s.onopen = source.onopen; s.onerror = source.onerror; source = s; }
  }

  // ------------------------------------------------------------------ commands
  function showResult(ok, text, detail) {
    const box = $("result");
    box.className = ok ? "ok" : "refused";
    box.replaceChildren(el("b", {}, ok ? "Done: " : "Refused: "), text, detail ? el("pre", {}, detail) : null, " ", el("button", { type: "button", onclick: () => (box.hidden = true) }, "close"));
    box.hidden = false;
  }
  async function send(body) {
    const headers = { "Content-Type": "application/json" };
    if (session.csrf) headers["X-CSRF-Token"] = session.csrf;
    let reply;
    try {
      const response = await fetch("/console/api/command", { method: "POST", headers, body: JSON.stringify(body), credentials: "same-origin" });
      reply = await response.json();
    } catch (err) {
      showResult(false, "the server did not answer (" + err + ")");
      return null;
    }
    const r = reply.result || {};
    if (reply.ok) showResult(true, r.explanation || (r.mission ? `mission ${r.mission} is ${r.state}` : body.command + " done"));
    else showResult(false, reply.error || "refused", r.validation || null);
    return reply;
  }
  function ask(text, body) {
    const dialog = $("confirm");
    $("confirm-text").textContent = text;
    dialog.returnValue = "";
    dialog.onclose = () => { if (dialog.returnValue === "ok") send(body); };
    dialog.showModal();
  }
  $("start").addEventListener("submit", async (e) => {
    e.preventDefault();
    const plan = $("plan-file").files[0];
    if (!plan) return showResult(false, "choose a plan file (Turtle) first");
    const fleet = $("fleet-file").files[0];
    const body = { command: "start" };
    if (/\.(plan|nmisz|nmis)$/i.test(plan.name)) {
      // A QGroundControl or Neptus file (a .nmisz is a zip): sent as base64, converted by the server.
      const bytes = new Uint8Array(await plan.arrayBuffer());
      let binary = "";
      for (let i = 0; i < bytes.length; i += 0x8000) binary += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
      body.plan_file = btoa(binary);
      body.plan_name = plan.name;
      body.vehicles = $("plan-vehicles").value;
    } else {
      body.plan = await plan.text();
    }
    if (fleet) body.fleet = await fleet.text();
    if ($("mode").value) body.mode = $("mode").value;
    ask(`Start the mission of ${plan.name}${fleet ? " with fleet " + fleet.name : ""}?`, body);
  });

  // ------------------------------------------------------------------ login
  function showSession() {
    $("who").textContent = session.operator ? "operator: " + session.operator : session.tokens ? "read-only" : "read-only (no operator tokens on this server)";
    $("login").hidden = !!session.operator || !session.tokens;
    $("logout").hidden = !session.operator;
    schedule({ missions: true, banner: true });
  }
  async function loadSession() {
    try {
      const r = await fetch("/console/api/session", { credentials: "same-origin" });
      session = await r.json();
    } catch (err) { /* read-only until the server answers */ }
    showSession();
  }
  $("login").addEventListener("submit", async (e) => {
    e.preventDefault();
    const r = await fetch("/console/api/login", { method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify({ token: $("token").value }), credentials: "same-origin" });
    const reply = await r.json();
    $("token").value = "";
    if (!reply.ok) return showResult(false, reply.error);
    session = { operator: reply.result.operator, csrf: reply.result.csrf, tokens: true };
    showSession();
  });
  $("logout").addEventListener("click", async () => {
    await fetch("/console/api/logout", { method: "POST", credentials: "same-origin" });
    session = { operator: null, csrf: null, tokens: session.tokens };
    showSession();
  });

  async function loadAudit() {
    try {
      const r = await fetch("/console/api/audit", { credentials: "same-origin" });
      if (!r.ok) return;
      for (const c of (await r.json()).commands) addAudit(c);
    } catch (err) { /* shown as they come */ }
  }

  setInterval(renderFleet, 1000); // the "last heard" ages
  window.mtrrConsole = { stats, latencies, view, send, map, markers, layers: { area: areaLayer, targets: targetLayer } };
  loadSession();
  loadAudit();
  connect();
})();
