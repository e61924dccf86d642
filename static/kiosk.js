// The kiosk: the viser scene full-screen, the bounce count and two live plots fed by the
// telemetry WebSocket. After a station restart the telemetry reconnects by timer and the
// scene frame is reloaded, because viser's own client retries only while it has focus.
"use strict";

const FORCE_WINDOW_S = 3.0;
const force = { t: [], f: [] };
let apexes = []; // [station time, apex, reference]
var apexesSeen = 0; // apex points received since the page loaded (read by the tests)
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

let live = false;
function onStatus(connected) {
  live = connected;
  document.getElementById("conn").textContent = connected ? "live" : "reconnecting…";
  document.body.classList.toggle("station-down", !connected);
  if (!connected) document.getElementById("kiosk-state").textContent = "station unreachable";
}

const MODE_NAMES = { "1d": "1D: straight up in the tube", "2d": "2D: sideways between two points" };

// What the visitor reads under the count: the mode, then what is happening or coming next.
function stateLine(m) {
  const mode = document.getElementById("kiosk-mode");
  mode.textContent = MODE_NAMES[m.mode] || m.mode;
  if (m.attract && m.state === "bouncing") return `demo · aiming at ${fmt(m.reference_height)} m`;
  if (m.state === "bouncing") return `aiming at ${fmt(m.reference_height)} m`;
  if (m.state === "idle" && m.next_demo_s !== null && m.next_demo_s !== undefined) {
    return `next demo in ${Math.ceil(m.next_demo_s)} s`;
  }
  if (m.state === "armed") return "ready to drop";
  if (m.state === "idle") return "waiting for the operator";
  return m.state;
}

function onMessage(m) {
  // The station restarted (new boot id): viser's client will not reconnect by itself
  // without focus, so the scene frame is loaded again.
  if (sceneBoot !== null && m.boot_id !== sceneBoot) { sceneBoot = null; loadScene(); }
  document.getElementById("bounces").textContent = m.bounces;
  document.getElementById("kiosk-state").textContent = stateLine(m);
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
  dirty = true;
  for (const a of m.apexes) apexes.push(a);
  apexesSeen += m.apexes.length;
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

// Round ticks: a step of 1, 2 or 5 times a power of ten, about four to an axis.
function niceStep(span, n = 4) {
  const raw = span / n;
  const p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const k of [1, 2, 2.5, 5, 10]) if (k * p >= raw) return k * p;
  return 10 * p;
}
function decimals(step) {
  for (let d = 0; d < 6; d++) if (Math.abs(step * 10 ** d - Math.round(step * 10 ** d)) < 1e-6) return d;
  return 6;
}

const FONT_PX = () => Math.max(14, Math.round(window.innerHeight / 48)); // 22 px at 1080
const PAD = () => ({ l: FONT_PX() * 3.2, b: FONT_PX() * 1.9, t: FONT_PX() * 0.6, r: 10 });

// Axes with round ticks and their units; gives the value-to-pixel maps.
function axes(g, w, h, yMax, yUnit, xTicks) {
  const px = FONT_PX(), p = PAD();
  const step = niceStep(yMax);
  const top = Math.ceil(yMax / step - 1e-9) * step;
  g.clearRect(0, 0, w, h);
  g.strokeStyle = "#3a4352"; g.fillStyle = "#c4ccd8"; g.lineWidth = 1;
  g.font = `${px}px system-ui`;
  const yOf = (v) => h - p.b - (v / top) * (h - p.b - p.t);
  g.textAlign = "right"; g.textBaseline = "middle";
  for (let v = 0; v <= top + 1e-9; v += step) {
    const y = yOf(v);
    g.beginPath(); g.moveTo(p.l, y); g.lineTo(w - p.r, y); g.stroke();
    g.fillText(`${v.toFixed(decimals(step))}${v + step > top + 1e-9 ? " " + yUnit : ""}`, p.l - 6, y);
  }
  g.textAlign = "center"; g.textBaseline = "top";
  for (const [x, text] of xTicks) {
    const half = g.measureText(text).width / 2;
    g.fillText(text, Math.min(Math.max(x, p.l + half), w - p.r - half), h - p.b + 4);
  }
  g.textAlign = "left"; g.textBaseline = "alphabetic";
  return yOf;
}

function drawForce() {
  const [g, w, h] = sizeCanvas(document.getElementById("force-plot"));
  const fMax = Math.max(10, ...force.f.map(Math.abs)) * 1.1;
  const p = PAD(), xOf = (dt) => p.l + (1 + dt / FORCE_WINDOW_S) * (w - p.l - p.r);
  const ticks = [];
  for (let s = -FORCE_WINDOW_S; s <= 0; s += 1) ticks.push([xOf(s), s === 0 ? "now" : `${s} s`]);
  const yOf = axes(g, w, h, fMax, "N", ticks);
  if (force.t.length < 2) return;
  const t1 = force.t[force.t.length - 1];
  g.strokeStyle = "#3d8bfd"; g.lineWidth = 3; g.beginPath();
  for (let i = 0; i < force.t.length; i++) {
    const x = xOf(force.t[i] - t1), y = yOf(Math.max(0, force.f[i]));
    i ? g.lineTo(x, y) : g.moveTo(x, y);
  }
  g.stroke();
}

const APEXES_SHOWN = 20;
function drawApex() {
  const [g, w, h] = sizeCanvas(document.getElementById("apex-plot"));
  // The axis spans the plant's reference range (GET /api/info) and every apex shown.
  const yMax = Math.max(apexAxis ?? reference ?? 1, ...apexes.map((a) => a[1] * 1.1));
  const p = PAD(), n = APEXES_SHOWN, step = (w - p.l - p.r - 20) / (n - 1);
  const xOf = (i) => p.l + 10 + i * step;
  const shown = apexes.slice(-n);
  const ticks = [[xOf(0), `${n} bounces ago`], [xOf(n - 1), "latest"]];
  const yOf = axes(g, w, h, yMax, "m", ticks);
  g.lineWidth = 3; g.strokeStyle = "#ff5a3c"; g.beginPath();
  shown.forEach((a, i) => { i ? g.lineTo(xOf(i), yOf(a[2])) : g.moveTo(xOf(i), yOf(a[2])); });
  if (!shown.length && reference !== null) { g.moveTo(p.l, yOf(reference)); g.lineTo(w - p.r, yOf(reference)); }
  g.stroke();
  g.fillStyle = "#3ccf7a";
  const r = Math.max(5, FONT_PX() / 3);
  shown.forEach((a, i) => { g.beginPath(); g.arc(xOf(i), yOf(a[1]), r, 0, 2 * Math.PI); g.fill(); });
}

// The plots are drawn once a frame only when a message brought something new: the page's
// main thread is shared with the scene's frame, which must keep its own frame rate.
let dirty = true;
function draw() { if (dirty) { dirty = false; drawForce(); drawApex(); } }
function frame() { draw(); requestAnimationFrame(frame); }
// requestAnimationFrame stops in a hidden page; a timer keeps the plots current anyway.
setInterval(() => { if (document.hidden) draw(); }, 500);
window.addEventListener("resize", () => { dirty = true; });

loadScene();
telemetry(onMessage, onStatus);
requestAnimationFrame(frame);
