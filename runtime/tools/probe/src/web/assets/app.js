// The live map: draws the network once from /network.json, then redraws the
// fleet and the sinks on every server-sent event of /events. Positions are
// the scenario's metres (x east, y north), scaled to the SVG. Colours come
// with the network (datamule_report::palette: one per UAV, apart from every
// other mark's), so the page, the GeoJSON and the MCAP agree.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const map = document.getElementById("map");
let net = null;
let frame = null;

function el(name, attrs, parent) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}

function colour(u) { return net.uavs[u] ? net.uavs[u].colour : "#000000"; }

// Scenario metres to SVG units: the bounding box with a margin, north up.
function makeFrame(points) {
  const xs = points.map(p => p[0]), ys = points.map(p => p[1]);
  const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  const span = Math.max(x1 - x0, y1 - y0, 1);
  const size = 1000, margin = 50, k = (size - 2 * margin) / span;
  return {
    size, k,
    at: p => [margin + (p[0] - x0) * k, size - margin - (p[1] - y0) * k],
    back: q => [x0 + (q[0] - margin) / k, y0 + (size - margin - q[1]) / k],
  };
}

// Latitude and longitude of a point in metres (the network's linear map
// about its centre; null on a run in metres).
function latlon(p) {
  const d = net.degrees;
  if (!d) return null;
  const dx = p[0] - d.at[0], dy = p[1] - d.at[1];
  return [d.lat[0] + d.lat[1] * dx + d.lat[2] * dy, d.lon[0] + d.lon[1] * dx + d.lon[2] * dy];
}

function fmtLatLon(g) {
  return `${Math.abs(g[0]).toFixed(5)}° ${g[0] < 0 ? "S" : "N"}, ${Math.abs(g[1]).toFixed(5)}° ${g[1] < 0 ? "W" : "E"}`;
}

function human(bytes) {
  if (bytes == null) return "-";
  const units = ["B", "KiB", "MiB", "GiB"];
  let v = bytes, i = 0;
  while (v >= 1024 && i < units.length - 1) { v /= 1024; i++; }
  return (i === 0 ? v.toFixed(0) : v.toFixed(1)) + " " + units[i];
}

// A UAV's marker: a triangle (sinks are circles, bases squares).
function uavShape(p, fill, parent) {
  const [x, y] = p;
  const pts = [[x, y - 11], [x + 10, y + 7], [x - 10, y + 7]].map(q => q.join(",")).join(" ");
  return el("polygon", { class: "uav", points: pts, fill }, parent);
}

// A round length for the scale bar: about a sixth of the map, 1, 2 or 5
// times a power of ten metres.
function scaleLength(k) {
  const want = frame.size / 6 / k;
  const p = Math.pow(10, Math.floor(Math.log10(want)));
  // 1 * p <= want always: p is the power of ten at or below it.
  return [5, 2, 1].map(m => m * p).find(m => m <= want);
}

function drawScaleBar() {
  const m = scaleLength(frame.k), w = m * frame.k;
  const x = 20, y = frame.size - 18;
  const g = el("g", { id: "scale-bar", "data-metres": m, "data-width": w }, map);
  el("line", { x1: x, y1: y, x2: x + w, y2: y }, g);
  el("line", { x1: x, y1: y - 5, x2: x, y2: y + 1 }, g);
  el("line", { x1: x + w, y1: y - 5, x2: x + w, y2: y + 1 }, g);
  el("text", { x: x + w / 2, y: y - 7, "text-anchor": "middle" }, g).textContent = m >= 1000 ? `${m / 1000} km` : `${m} m`;
}

function drawCorners() {
  if (!net.degrees) return;
  const nw = latlon(frame.back([0, 0])), se = latlon(frame.back([frame.size, frame.size]));
  const g = el("g", { id: "corners" }, map);
  el("text", { class: "corner", x: 6, y: 14 }, g).textContent = fmtLatLon(nw);
  el("text", { class: "corner", x: frame.size - 6, y: frame.size - 6, "text-anchor": "end" }, g).textContent = fmtLatLon(se);
}

function nodeTitle(id, n) {
  return n.latlon ? `${id}: ${fmtLatLon(n.latlon)}` : `${id}: ${n.pos[0].toFixed(0)} m E, ${n.pos[1].toFixed(0)} m N`;
}

function drawNetwork() {
  const all = net.bases.map(b => b.pos).concat(net.sinks.map(s => s.pos));
  frame = makeFrame(all);
  map.setAttribute("viewBox", `0 0 ${frame.size} ${frame.size}`);
  map.replaceChildren();
  const links = el("g", { id: "links" }, map);
  for (const l of net.links) {
    const a = frame.at([l[0], l[1]]), b = frame.at([l[2], l[3]]);
    el("line", { class: "link", x1: a[0], y1: a[1], x2: b[0], y2: b[1], stroke: net.colours.link }, links);
  }
  el("g", { id: "routes" }, map);
  const sinks = el("g", { id: "sinks" }, map);
  net.sinks.forEach((s, i) => {
    const p = frame.at(s.pos);
    const g = el("g", { class: "sink", "data-sink": i }, sinks);
    el("title", {}, g).textContent = nodeTitle(s.id, s);
    el("circle", { cx: p[0], cy: p[1], r: 6, fill: net.colours.sink_idle }, g);
    el("text", { x: p[0] + 8, y: p[1] - 6 }, g).textContent = s.id;
  });
  const bases = el("g", { id: "bases" }, map);
  for (const b of net.bases) {
    const p = frame.at(b.pos);
    const g = el("g", { class: "base-marker" }, bases);
    el("title", {}, g).textContent = nodeTitle(b.id, b);
    el("rect", { class: "base", x: p[0] - 8, y: p[1] - 8, width: 16, height: 16, fill: net.colours.base }, g);
    el("text", { class: "base-label", x: p[0] - 10, y: p[1] + 4, "text-anchor": "end" }, g).textContent = b.id;
  }
  // Under the fleet, so a UAV flying past is never hidden.
  drawScaleBar();
  drawCorners();
  el("g", { id: "fleet" }, map);
  drawLegend();
  document.getElementById("title").textContent = "datamule: " + net.name;
  const pointer = document.getElementById("pointer");
  map.addEventListener("mousemove", e => {
    const m = map.getScreenCTM();
    if (!m) return;
    const q = new DOMPoint(e.clientX, e.clientY).matrixTransform(m.inverse());
    const p = frame.back([q.x, q.y]);
    const g = latlon(p);
    pointer.textContent = g ? fmtLatLon(g) : `${p[0].toFixed(0)} m E, ${p[1].toFixed(0)} m N`;
  });
  map.addEventListener("mouseleave", () => { pointer.textContent = ""; });
}

// One row per kind of mark, each with a swatch drawn as on the map.
function drawLegend() {
  const c = net.colours;
  const rows = [
    ["base", "base station", s => el("rect", { x: 6, y: 3, width: 14, height: 14, fill: c.base }, s)],
    ["sink-idle", "sink, nothing pending", s => el("circle", { cx: 13, cy: 10, r: 6, fill: c.sink_idle }, s)],
    ["sink-fresh", "sink, fresh data pending", s => el("circle", { cx: 13, cy: 10, r: 6, fill: c.sink_fresh }, s)],
    ["sink-old", "sink, data two revisit periods old (size: readings pending)",
      s => el("circle", { cx: 13, cy: 10, r: 8, fill: c.sink_old }, s)],
    ["uav", "UAV, in its colour (see UAVs)", s => uavShape([13, 11], colour(0), s)],
    ["route", "a UAV's remaining route", s => el("line", { class: "route", x1: 0, y1: 10, x2: 26, y2: 10, stroke: colour(0) }, s)],
    ["link", "a link of P (sink-to-sink links of a complete P not drawn)",
      s => el("line", { class: "link", x1: 0, y1: 10, x2: 26, y2: 10, stroke: c.link, "stroke-width": 2 }, s)],
    ["scale", "scale bar (bottom left)" + (net.geo ? "; corners and pointer in latitude, longitude" : "; pointer in metres"),
      s => { el("line", { x1: 2, y1: 13, x2: 24, y2: 13, stroke: "#333", "stroke-width": 1.5 }, s);
             el("line", { x1: 2, y1: 8, x2: 2, y2: 14, stroke: "#333", "stroke-width": 1.5 }, s);
             el("line", { x1: 24, y1: 8, x2: 24, y2: 14, stroke: "#333", "stroke-width": 1.5 }, s); }],
  ];
  const table = document.getElementById("legend");
  table.replaceChildren();
  for (const [key, text, draw] of rows) {
    const tr = document.createElement("tr");
    tr.dataset.legend = key;
    const a = document.createElement("td"), b = document.createElement("td");
    const s = el("svg", { width: 26, height: 20, viewBox: "0 0 26 20", class: "swatch-svg" }, a);
    draw(s);
    b.textContent = text;
    tr.append(a, b);
    table.appendChild(tr);
  }
}

// Markers of UAVs at one place (at a base, say) spread on a small circle
// around it, so each shows; the others stay where they are.
function fanOut(points) {
  const out = points.map(p => p.slice());
  const done = new Set();
  points.forEach((p, i) => {
    if (done.has(i)) return;
    const group = points.map((_, j) => j).filter(j => !done.has(j) && Math.hypot(points[j][0] - p[0], points[j][1] - p[1]) < 12);
    group.forEach(j => done.add(j));
    if (group.length < 2) return;
    const r = 10 + 2 * group.length;
    group.forEach((j, k) => {
      const a = -Math.PI / 2 + 2 * Math.PI * k / group.length;
      out[j] = [p[0] + r * Math.cos(a), p[1] + r * Math.sin(a)];
    });
  });
  return out;
}

function overlaps(a, b) {
  return a.x < b.x + b.width && b.x < a.x + a.width && a.y < b.y + b.height && b.y < a.y + a.height;
}

// UAV labels that never overlap each other, a base's label or a marker:
// each takes the first free place right of its marker, stepping down, then
// up, then to the left.
function placeLabels(labels, markers) {
  const taken = [...document.querySelectorAll("#bases .base-label")].map(t => t.getBBox()).concat(markers);
  const places = [];
  for (let k = 0; k < 8; k++) places.push([12, 4 + 14 * k], [12, 4 - 14 * (k + 1)]);
  for (const { text, p } of labels) {
    const w = text.getBBox().width, h = 12;
    const free = places.concat(places.map(([dx, dy]) => [-dx - w, dy]))
      .find(([dx, dy]) => {
        const box = { x: p[0] + dx, y: p[1] + dy - h + 2, width: w, height: h };
        return !taken.some(t => overlaps(box, t));
      }) || [12, 4];
    text.setAttribute("x", p[0] + free[0]);
    text.setAttribute("y", p[1] + free[1]);
    taken.push({ x: p[0] + free[0], y: p[1] + free[1] - h + 2, width: w, height: h });
  }
}

function renderClock(state) {
  const clock = document.getElementById("clock");
  const badge = document.getElementById("run-state");
  if (state.phase === "starting") {
    clock.textContent = (state.starting && state.starting.text) || "waiting for the run to start";
    delete clock.dataset.now;
    badge.textContent = "starting";
    badge.className = "badge starting";
    return;
  }
  clock.textContent = `t = ${state.now.toFixed(2)} min`;
  clock.dataset.now = state.now;
  clock.dataset.mono = state.mono_ns;
  badge.textContent = state.live ? (state.phase === "drain" ? "draining" : "running") : "ended";
  badge.className = "badge" + (state.live ? (state.phase === "drain" ? " drain" : "") : " ended");
}

function render(state) {
  if (!net || !state.uavs) return;
  renderClock(state);

  const bySink = new Map(state.sinks.map(s => [s.sink, s]));
  document.querySelectorAll("#sinks .sink").forEach(g => {
    const i = Number(g.dataset.sink), s = bySink.get(i), c = g.querySelector("circle");
    // The server colours it (datamule_report::palette::sink), by the age of
    // its oldest pending reading.
    c.setAttribute("fill", s ? s.colour : net.colours.sink_idle);
    c.setAttribute("r", 6 + Math.min(8, Math.sqrt(s ? s.pending : 0) * 2));
    g.dataset.pending = s ? s.pending : 0;
  });

  const routes = document.getElementById("routes");
  const fleet = document.getElementById("fleet");
  routes.replaceChildren();
  fleet.replaceChildren();
  const labels = [], markers = [];
  const drawnAt = fanOut(state.uavs.map(u => frame.at([u.x, u.y])));
  state.uavs.forEach((u, i) => {
    const at = frame.at([u.x, u.y]), p = drawnAt[i];
    if (u.route.length > 0) {
      const pts = [at].concat(u.route.map(q => frame.at(q))).map(q => q.join(",")).join(" ");
      el("polyline", { class: "route", points: pts, stroke: colour(u.uav) }, routes);
    }
    const g = el("g", {
      class: "uav-marker", "data-uav": u.uav, "data-id": u.id, "data-x": u.x, "data-y": u.y,
      "data-seq": u.seq, "data-incarnation": u.incarnation, "data-phase": u.phase,
      "data-colour": colour(u.uav), "data-cx": p[0], "data-cy": p[1],
    }, fleet);
    el("title", {}, g).textContent = `${u.id}: ${u.status}`;
    uavShape(p, colour(u.uav), g);
    markers.push({ x: p[0] - 10, y: p[1] - 11, width: 20, height: 18 });
    const text = el("text", { class: "uav-label", x: p[0] + 12, y: p[1] + 4 }, g);
    text.textContent = u.id;
    labels.push({ text, p });
  });
  placeLabels(labels, markers);

  const tbody = document.querySelector("#uavs tbody");
  tbody.replaceChildren();
  for (const u of state.uavs) {
    const tr = document.createElement("tr");
    tr.dataset.uav = u.uav;
    const battery = u.battery == null ? "-" : `${Math.max(0, 100 * u.battery_left / u.battery).toFixed(0)} %`;
    const carried = `${u.carried_readings} (${human(u.carried_bytes)}${u.memory == null ? "" : " / " + human(u.memory)})`;
    for (const [text, cls] of [["", ""], [u.id, ""], [u.status, "status"], [battery, "num"], [carried, "num"]]) {
      const td = document.createElement("td");
      td.textContent = text;
      if (cls) td.className = cls;
      tr.appendChild(td);
    }
    const sw = document.createElementNS(SVG, "svg");
    for (const [k, v] of Object.entries({ width: 18, height: 16, viewBox: "0 0 22 20", class: "swatch-svg" })) sw.setAttribute(k, v);
    uavShape([11, 11], colour(u.uav), sw);
    tr.firstChild.appendChild(sw);
    tbody.appendChild(tr);
  }

  const c = state.counters;
  const title = document.getElementById("counters-title");
  title.textContent = c.final ? "Counters (final, from summary.json)" : "Counters";
  title.dataset.final = c.final ? "true" : "false";
  const rows = [["produced", c.produced], ["delivered", c.delivered], ["buffered at sinks", c.buffered],
                ["carried by UAVs", c.carried], ["dropped (buffers full)", c.dropped], ["lost", c.lost == null ? "at the end" : c.lost],
                ["restarts", c.restarts], ["refused messages", c.refused]];
  const table = document.getElementById("counters");
  table.replaceChildren();
  for (const [name, v] of rows) {
    const tr = document.createElement("tr");
    tr.dataset.counter = name.split(" ")[0];
    const a = document.createElement("td"), b = document.createElement("td");
    a.textContent = name;
    b.textContent = v == null ? "-" : String(v);
    if (name === "lost" && c.lost == null) b.title = "counted by the run's summary, from the whole accounting";
    b.className = "num";
    tr.append(a, b);
    table.appendChild(tr);
  }
}

async function start() {
  const r = await fetch("/network.json");
  net = await r.json();
  drawNetwork();
  render(await (await fetch("/state.json")).json());
  const events = new EventSource("/events");
  events.onmessage = e => render(JSON.parse(e.data));
  events.onerror = () => {
    document.getElementById("run-state").textContent = "disconnected";
  };
}

start().catch(e => console.error("live map: " + e));
