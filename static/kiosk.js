// The kiosk: the viser scene full-screen, the bounce count and two live plots fed by the
// telemetry WebSocket. After a station restart the telemetry reconnects by timer and the
// scene frame is reloaded, because viser's own client retries only while it has focus.
"use strict";

const FORCE_WINDOW_S = 3.0;
const force = { t: [], f: [] };
let apexes = []; // [t, apex, reference]
let reference = null;
let apexAxis = null; // the plant's highest reference height (GET /api/info), m
let sceneBoot = null; // the station start the scene frame was loaded for

// viser's own panel and notifications are hidden: the kiosk shows the scene only.
const HIDE_VISER_UI = `.mantine-Paper-root, .mantine-Notifications-root { display: none !important; }`;

function hideViserUi() {
  const doc = document.getElementById("scene").contentDocument;
  if (!doc || doc.getElementById("kiosk-hide")) return;
  const style = doc.createElement("style");
  style.id = "kiosk-hide";
  style.textContent = HIDE_VISER_UI;
  (doc.head || doc.documentElement).appendChild(style);
}
document.getElementById("scene").addEventListener("load", hideViserUi);

async function loadScene() {
  try {
    const info = await (await fetch("/api/info", { cache: "no-store" })).json();
    sceneBoot = info.boot_id;
    apexAxis = info.reference_max;
    const host = location.hostname;
    const params = new URLSearchParams({ websocket: `ws://${host}:${info.viser_port}` });
    const flags = "&hideViserLogo&darkMode";
    document.getElementById("scene").src = `/viser/?${params}${flags}&t=${Date.now()}`;
  } catch (e) {
    setTimeout(loadScene, 1000);
  }
}

function onStatus(connected) {
  document.getElementById("conn").textContent = connected ? "live" : "reconnecting…";
}

function onMessage(m) {
  // The station restarted (new boot id): viser's client will not reconnect by itself
  // without focus, so the scene frame is loaded again.
  if (sceneBoot !== null && m.boot_id !== sceneBoot) { sceneBoot = null; loadScene(); }
  document.getElementById("bounces").textContent = m.bounces;
  const state = m.attract ? `${m.state} · demo` : m.state;
  document.getElementById("kiosk-state").textContent =
    `${state} · reference ${fmt(m.reference_height)} m`;
  reference = m.reference_height;
  for (let i = 0; i < m.force.t.length; i++) {
    force.t.push(m.force.t[i]);
    force.f.push(m.force.f[i]);
  }
  const tEnd = force.t.length ? force.t[force.t.length - 1] : 0;
  let cut = 0;
  while (cut < force.t.length && force.t[cut] < tEnd - FORCE_WINDOW_S) cut++;
  if (cut) { force.t.splice(0, cut); force.f.splice(0, cut); }
  if (force.t.length && force.t[0] > tEnd) { force.t.length = 0; force.f.length = 0; }
  for (const a of m.apexes) apexes.push(a);
  if (apexes.length > 40) apexes = apexes.slice(-40);
  if (m.state === "armed") apexes = [];
}

function sizeCanvas(c) {
  const r = c.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  if (c.width !== Math.round(r.width * dpr)) c.width = Math.round(r.width * dpr);
  if (c.height !== Math.round(r.height * dpr)) c.height = Math.round(r.height * dpr);
  const g = c.getContext("2d");
  g.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [g, r.width, r.height];
}

function axes(g, w, h, yMax, label) {
  g.clearRect(0, 0, w, h);
  g.strokeStyle = "#3a4352"; g.fillStyle = "#8a94a3"; g.lineWidth = 1;
  g.font = "12px system-ui";
  for (let k = 0; k <= 4; k++) {
    const y = h - 16 - (k / 4) * (h - 24);
    g.beginPath(); g.moveTo(36, y); g.lineTo(w, y); g.stroke();
    g.fillText((yMax * k / 4).toFixed(label), 2, y + 4);
  }
}

function drawForce() {
  const [g, w, h] = sizeCanvas(document.getElementById("force-plot"));
  const fMax = Math.max(10, ...force.f.map(Math.abs)) * 1.1;
  axes(g, w, h, fMax, 0);
  if (force.t.length < 2) return;
  const t1 = force.t[force.t.length - 1], t0 = t1 - FORCE_WINDOW_S;
  g.strokeStyle = "#3d8bfd"; g.lineWidth = 2; g.beginPath();
  for (let i = 0; i < force.t.length; i++) {
    const x = 36 + ((force.t[i] - t0) / FORCE_WINDOW_S) * (w - 36);
    const y = h - 16 - (Math.max(0, force.f[i]) / fMax) * (h - 24);
    i ? g.lineTo(x, y) : g.moveTo(x, y);
  }
  g.stroke();
}

function drawApex() {
  const [g, w, h] = sizeCanvas(document.getElementById("apex-plot"));
  // The axis spans the plant's reference range (GET /api/info) and every apex shown.
  const yMax = Math.max(apexAxis ?? reference ?? 1, ...apexes.map((a) => a[1] * 1.1));
  axes(g, w, h, yMax, 1);
  const n = 20, step = (w - 46) / (n - 1);
  const shown = apexes.slice(-n);
  const yOf = (v) => h - 16 - (v / yMax) * (h - 24);
  g.lineWidth = 2; g.strokeStyle = "#ff5a3c"; g.beginPath();
  shown.forEach((a, i) => { const x = 40 + i * step; i ? g.lineTo(x, yOf(a[2])) : g.moveTo(x, yOf(a[2])); });
  if (!shown.length && reference !== null) { g.moveTo(40, yOf(reference)); g.lineTo(w, yOf(reference)); }
  g.stroke();
  g.fillStyle = "#3ccf7a";
  shown.forEach((a, i) => { g.beginPath(); g.arc(40 + i * step, yOf(a[1]), 5, 0, 2 * Math.PI); g.fill(); });
}

function frame() { drawForce(); drawApex(); requestAnimationFrame(frame); }
// requestAnimationFrame stops in a hidden page; a timer keeps the plots current anyway.
setInterval(() => { if (document.hidden) { drawForce(); drawApex(); } }, 500);

loadScene();
telemetry(onMessage, onStatus);
requestAnimationFrame(frame);
