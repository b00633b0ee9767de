"use strict";
// The FaceAR console: status and weights from /api/events (Server-Sent Events), the camera
// view and the rendered face as MJPEG, calibration through POST /api/calibrate.
const $ = (id) => document.getElementById(id);
const ANGLE_RANGE = 45; // degrees at the end of a head-angle bar
const rows = new Map(); // bar name -> {fill, num}
let lastTakes = null;
let lastState = null;
let events = null;

function bar(container, name, value, signed) {
  let row = rows.get(container.id + name);
  if (!row) {
    const label = document.createElement("span");
    label.textContent = name;
    const track = document.createElement("div");
    track.className = signed ? "bar signed" : "bar";
    track.dataset.name = name;
    const fill = document.createElement("i");
    track.appendChild(fill);
    const num = document.createElement("span");
    num.className = "num";
    container.append(label, track, num);
    row = { fill, num };
    rows.set(container.id + name, row);
  }
  if (value === null || value === undefined) {
    row.fill.style.width = "0";
    row.num.textContent = "–";
    return;
  }
  if (signed) { // centre at 50 %, to the right for positive angles
    const f = Math.max(-1, Math.min(1, value / ANGLE_RANGE));
    row.fill.style.left = (50 + Math.min(0, f) * 50) + "%";
    row.fill.style.width = Math.abs(f) * 50 + "%";
    row.num.textContent = value.toFixed(1) + "°";
  } else {
    row.fill.style.width = Math.max(0, Math.min(1, value)) * 100 + "%";
    row.num.textContent = value.toFixed(2);
  }
  row.fill.parentElement.dataset.value = value;
}

function facts(dl, pairs) {
  dl.replaceChildren();
  for (const [k, v] of pairs) {
    const dt = document.createElement("dt");
    dt.textContent = k;
    const dd = document.createElement("dd");
    dd.textContent = v === null || v === undefined ? "–" : v;
    dl.append(dt, dd);
  }
}

function duration(s) {
  s = Math.round(s);
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60);
  return (h ? h + " h " : "") + (h || m ? m + " min " : "") + (s % 60) + " s";
}

function pill(text, kind) {
  const p = $("state");
  p.textContent = text;
  p.className = "pill " + kind;
}

function onSample(s) {
  for (const [name, w] of Object.entries(s.weights)) bar($("weights"), name, w, false);
  const rot = s.rotation || {};
  for (const name of ["pitch", "yaw", "roll"]) bar($("angles"), name, rot[name] ?? null, true);
  showCalibration(s.calibration);
}

function showCalibration(cal) {
  $("cal-state").textContent = cal.state;
  const busy = cal.state === "calibrating";
  $("calibrate").disabled = busy;
  $("reset").disabled = busy;
  const frac = cal.needed ? cal.collected / cal.needed : (cal.state === "calibrated" ? 1 : 0);
  $("cal-bar").style.width = Math.min(1, frac) * 100 + "%";
  $("cal-count").textContent = busy ? `${cal.collected} / ${cal.needed} samples` :
    (cal.takes ? `${cal.takes} take(s) completed` : "");
  if (lastTakes !== null && cal.takes > lastTakes) $("cal-note").textContent = "take complete";
  if (cal.takes !== lastTakes || cal.state !== lastState) loadCalibration();
  lastTakes = cal.takes;
  lastState = cal.state;
}

async function loadCalibration() {
  const r = await fetch("/api/calibration");
  if (!r.ok) return;
  const doc = await r.json();
  const body = $("cal-table");
  body.replaceChildren();
  const shapes = doc.calibration ? doc.calibration.shapes : {};
  for (const [name, s] of Object.entries(shapes)) {
    const tr = document.createElement("tr");
    for (const v of [name, s.min, s.neutral, s.max]) {
      const td = document.createElement("td");
      td.textContent = typeof v === "number" ? v.toFixed(4) : (v ?? "–");
      tr.appendChild(td);
    }
    body.appendChild(tr);
  }
  $("cal-result").querySelector("summary").textContent =
    `Ranges in use (${doc.source || "none"}, ${Object.keys(shapes).length} channels)`;
}

function onStatus(st) {
  const run = st.run || {};
  const cam = st.camera || {};
  if (st.health !== "ok") pill(st.health, "bad");
  else if (cam.state !== "streaming") pill("camera " + cam.state, "warn");
  else pill(st.face ? "tracking" : "no face", st.face ? "ok" : "warn");
  $("uptime").textContent = "up " + duration(st.uptime_s);
  const ms = (s) => (s === null || s === undefined ? null : (s * 1000).toFixed(1) + " ms");
  facts($("health"), [
    ["frames per second", st.fps.toFixed(1)],
    ["latency (recent)", ms(run.latency_s_recent)],
    ["latency (max)", ms(run.latency_s_max)],
    ["processed", run.processed], ["dropped", run.dropped], ["with a face", run.faces],
    ["health", st.health], ["uptime", duration(st.uptime_s)],
  ]);
  facts($("camera-facts"), [
    ["state", cam.state], ["device", cam.name], ["lost", cam.lost], ["re-opened", cam.reopens],
    ["error", cam.error],
  ]);
  $("camera-state").textContent = "(" + cam.state + ")";
  const outs = $("outputs");
  outs.replaceChildren();
  const names = Object.keys(st.outputs || {});
  if (!names.length) outs.textContent = "none configured";
  for (const name of names) {
    const o = st.outputs[name];
    const div = document.createElement("div");
    div.className = "output";
    const where = (o.host !== undefined ? `${o.host}:${o.port}` : o.port) + ` (${o.protocol})`;
    const state = o.open === undefined ? "sending" : (o.open ? "connected" : "reconnecting");
    div.innerHTML = "<b></b> <span></span><br><small></small>";
    div.querySelector("b").textContent = name;
    const s = div.querySelector("span");
    s.textContent = state;
    s.className = state === "reconnecting" ? "bad" : "good";
    const lat = o.latency_ms;  // camera capture to written, over the last 1000 frames
    const e2e = lat ? `, camera to out p50/p95/p99 ${lat.p50_ms}/${lat.p95_ms}/${lat.p99_ms} ms` : "";
    div.querySelector("small").textContent =
      `${where}: sent ${o.sent}, dropped ${o.dropped}, reconnects ${o.reconnects}${e2e}`;
    outs.appendChild(div);
  }
  const web = st.web || {};
  const face = $("face");
  if (web.face_stream && !(st.render || {}).error) {
    if (!face.src) face.src = web.face_stream;
    face.hidden = false;
    $("face-off").hidden = true;
  } else {
    face.hidden = true;
    $("face-off").hidden = false;
    $("face-off").textContent = "Rendered face: off" +
      ((st.render || {}).error ? " (" + st.render.error + ")" : " (render.sinks, web.face_stream)");
  }
  $("footer").textContent = `pid ${st.pid} · config ${st.config.source}`;
  showCalibration(st.calibration);
}

async function post(path) {
  const r = await fetch(path, { method: "POST", headers: { "Content-Type": "application/json" },
    body: "{}" });
  const doc = await r.json().catch(() => ({}));
  if (r.status === 401 || r.status === 403) showToken();
  return doc;
}

function showToken() {
  $("token-box").hidden = false;
  pill("token needed", "bad");
}

function connect() {
  $("camera").src = "/camera.mjpg";
  events = new EventSource("/api/events");
  events.addEventListener("sample", (e) => onSample(JSON.parse(e.data)));
  events.addEventListener("status", (e) => onStatus(JSON.parse(e.data)));
  events.onerror = () => pill("reconnecting…", "warn");
}

async function start() {
  $("token-form").addEventListener("submit", (e) => {
    e.preventDefault();
    location.href = "/?token=" + encodeURIComponent($("token-input").value.trim());
  });
  $("calibrate").addEventListener("click", async () => {
    $("cal-note").textContent = "";
    const doc = await post("/api/calibrate");
    if (doc.calibration) showCalibration(doc.calibration);
    if (doc.accepted === false) $("cal-note").textContent = "a take is already running";
  });
  $("reset").addEventListener("click", async () => {
    if (!confirm("Back to the default ranges? The saved calibration is kept as a .previous file.")) return;
    const doc = await post("/api/calibration/reset");
    $("cal-note").textContent = doc.reset ? "reset: " + doc.message : (doc.message || "");
    loadCalibration();
  });
  const r = await fetch("/api/status");
  if (r.status === 401 || r.status === 403) { showToken(); return; }
  onStatus(await r.json());
  connect();
}

start();
