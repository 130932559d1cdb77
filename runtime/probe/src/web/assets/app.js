// The live map: draws the network once from /network.json, then redraws the
// fleet and the sinks on every server-sent event of /events. Positions are
// the scenario's metres (x east, y north), scaled to the SVG.
"use strict";

const COLOURS = ["#e63946", "#2a9d8f", "#f4a261", "#457b9d", "#9b5de5", "#00bbf9", "#f15bb5", "#8ac926"];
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

function colour(u) { return COLOURS[u % COLOURS.length]; }

// Scenario metres to SVG units: the bounding box with a margin, north up.
function makeFrame(points) {
  const xs = points.map(p => p[0]), ys = points.map(p => p[1]);
  const x0 = Math.min(...xs), x1 = Math.max(...xs), y0 = Math.min(...ys), y1 = Math.max(...ys);
  const span = Math.max(x1 - x0, y1 - y0, 1);
  const size = 1000, margin = 40, k = (size - 2 * margin) / span;
  return { size, at: p => [margin + (p[0] - x0) * k, size - margin - (p[1] - y0) * k] };
}

function human(bytes) {
  if (bytes == null) return "-";
  const units = ["B", "KiB", "MiB", "GiB"];
  let v = bytes, i = 0;
  while (v >= 1024 && i < units.length - 1) { v /= 1024; i++; }
  return (i === 0 ? v.toFixed(0) : v.toFixed(1)) + " " + units[i];
}

function drawNetwork() {
  const all = net.bases.map(b => b.pos).concat(net.sinks.map(s => s.pos));
  frame = makeFrame(all);
  map.setAttribute("viewBox", `0 0 ${frame.size} ${frame.size}`);
  map.replaceChildren();
  const links = el("g", { id: "links" }, map);
  for (const l of net.links) {
    const a = frame.at([l[0], l[1]]), b = frame.at([l[2], l[3]]);
    el("line", { class: "link", x1: a[0], y1: a[1], x2: b[0], y2: b[1] }, links);
  }
  el("g", { id: "routes" }, map);
  const sinks = el("g", { id: "sinks" }, map);
  net.sinks.forEach((s, i) => {
    const p = frame.at(s.pos);
    const g = el("g", { class: "sink", "data-sink": i }, sinks);
    el("circle", { cx: p[0], cy: p[1], r: 6, fill: "#bbb" }, g);
    el("text", { x: p[0] + 8, y: p[1] - 6 }, g).textContent = s.id;
  });
  const bases = el("g", { id: "bases" }, map);
  for (const b of net.bases) {
    const p = frame.at(b.pos);
    el("rect", { class: "base", x: p[0] - 8, y: p[1] - 8, width: 16, height: 16 }, bases);
    el("text", { x: p[0] + 10, y: p[1] + 14 }, bases).textContent = b.id;
  }
  el("g", { id: "fleet" }, map);
  document.getElementById("title").textContent = "datamule: " + net.name;
}

function sinkColour(s, revisit) {
  if (!s || s.pending === 0 || s.age == null) return "#bbb";
  // Green when fresh, red once the oldest pending reading is two revisit
  // periods old (or 5 minutes, for sinks that are always ready).
  const f = Math.min(1, s.age / Math.max(2 * revisit, 5));
  const r = Math.round(42 + f * (214 - 42)), g = Math.round(157 + f * (40 - 157)), b = Math.round(143 + f * (40 - 143));
  return `rgb(${r},${g},${b})`;
}

function render(state) {
  if (!net || !state.uavs) return;
  const clock = document.getElementById("clock");
  clock.textContent = `t = ${state.now.toFixed(2)} min`;
  clock.dataset.now = state.now;
  const badge = document.getElementById("run-state");
  badge.textContent = state.live ? (state.phase === "drain" ? "draining" : "running") : "ended";
  badge.className = "badge" + (state.live ? (state.phase === "drain" ? " drain" : "") : " ended");

  const bySink = new Map(state.sinks.map(s => [s.sink, s]));
  document.querySelectorAll("#sinks .sink").forEach(g => {
    const i = Number(g.dataset.sink), s = bySink.get(i), c = g.querySelector("circle");
    c.setAttribute("fill", sinkColour(s, net.sinks[i].revisit));
    c.setAttribute("r", 6 + Math.min(8, Math.sqrt(s ? s.pending : 0) * 2));
    g.dataset.pending = s ? s.pending : 0;
  });

  const routes = document.getElementById("routes");
  const fleet = document.getElementById("fleet");
  routes.replaceChildren();
  fleet.replaceChildren();
  for (const u of state.uavs) {
    const p = frame.at([u.x, u.y]);
    if (u.route.length > 0) {
      const pts = [p].concat(u.route.map(q => frame.at(q))).map(q => q.join(",")).join(" ");
      el("polyline", { class: "route", points: pts, stroke: colour(u.uav) }, routes);
    }
    const g = el("g", {
      class: "uav-marker", "data-uav": u.uav, "data-id": u.id, "data-x": u.x, "data-y": u.y,
      "data-seq": u.seq, "data-incarnation": u.incarnation, "data-phase": u.phase,
    }, fleet);
    el("circle", { class: "uav", cx: p[0], cy: p[1], r: 9, fill: colour(u.uav) }, g);
    el("text", { x: p[0] + 11, y: p[1] + 4, "font-weight": "bold" }, g).textContent = u.id;
  }

  const tbody = document.querySelector("#uavs tbody");
  tbody.replaceChildren();
  for (const u of state.uavs) {
    const tr = document.createElement("tr");
    const battery = u.battery == null ? "-" : `${Math.max(0, 100 * u.battery_left / u.battery).toFixed(0)} %`;
    const carried = `${u.carried_readings} (${human(u.carried_bytes)}${u.memory == null ? "" : " / " + human(u.memory)})`;
    for (const [text, cls] of [["", ""], [u.id, ""], [u.phase, ""], [battery, "num"], [carried, "num"]]) {
      const td = document.createElement("td");
      td.textContent = text;
      if (cls) td.className = cls;
      tr.appendChild(td);
    }
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = colour(u.uav);
    tr.firstChild.appendChild(sw);
    tbody.appendChild(tr);
  }

  const c = state.counters;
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
