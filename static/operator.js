// The operator's tablet page: login, settings, actions, live state. Buttons the current
// state does not allow are disabled (the server refuses them with 409 anyway).
"use strict";

let token = sessionStorage.getItem("tflex-token");
let info = null;
let last = null;
let refTimer = null;
const $ = (id) => document.getElementById(id);

function say(text, ok = false) {
  $("message").textContent = text || "";
  $("message").style.color = ok ? "var(--dim)" : "var(--warn)";
}

async function api(method, path, body) {
  const headers = { "Content-Type": "application/json" };
  if (token) headers.Authorization = `Bearer ${token}`;
  const r = await fetch(path, { method, headers, body: body ? JSON.stringify(body) : undefined });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (r.status === 401 && path !== "/api/login") { token = null; showLogin(); }
  if (!r.ok) {
    const d = data && data.detail;
    const text = Array.isArray(d) ? d.map((x) => x.msg).join("; ") : (d || r.statusText);
    throw new Error(text);
  }
  return data;
}

function showLogin() {
  $("login").classList.toggle("hidden", !!token);
  $("controls").classList.toggle("hidden", !token);
  if (!token) showPinWarning(0, 0);
}

// Someone guessing the PIN: the station counts wrong PINs from every address.
function showPinWarning(wrong, lockedFor) {
  const w = $("pin-warning");
  let text = "";
  if (wrong > 0) text = `${wrong} wrong PIN${wrong === 1 ? "" : "s"} in the last hour`;
  if (lockedFor > 0) text += `; new logins refused for ${Math.ceil(lockedFor)} s`;
  w.textContent = text;
  w.classList.toggle("hidden", !text);
}

async function checkPins() {
  if (!token) return;
  try {
    const r = await api("GET", "/api/session");
    showPinWarning(r.wrong_pins_last_hour, r.logins_locked_for_s);
  } catch (e) { /* shown by the next check */ }
}
setInterval(checkPins, 15000);

$("login-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  try {
    const out = await api("POST", "/api/login", { pin: $("pin").value });
    token = out.token;
    sessionStorage.setItem("tflex-token", token);
    $("pin").value = "";
    $("login-message").textContent = "";
    showLogin();
    showPinWarning(out.wrong_pins_last_hour || 0, 0);
  } catch (e) {
    $("login-message").textContent = e.message;
  }
});

async function putSettings(changes) {
  try {
    await api("PUT", "/api/settings", changes);
    say("");
  } catch (e) { say(e.message); }
}

for (const b of document.querySelectorAll("[data-action]")) {
  b.addEventListener("click", async () => {
    try {
      const out = await api("POST", `/api/${b.dataset.action}`);
      say(`${b.dataset.action}: ${out.state}`, true);
    } catch (e) { say(e.message); }
  });
}
for (const b of document.querySelectorAll("[data-mode]")) {
  b.addEventListener("click", () => putSettings({ mode: b.dataset.mode }));
}

function refChanged(v) {
  $("ref-value").textContent = `${fmt(v)} m`;
  clearTimeout(refTimer);
  refTimer = setTimeout(async () => {
    await putSettings({ reference_height: Number(v) });
    refTimer = null;
  }, 250);
}
$("ref").addEventListener("input", () => refChanged($("ref").value));
$("ref-down").addEventListener("click", () => { $("ref").stepDown(); refChanged($("ref").value); });
$("ref-up").addEventListener("click", () => { $("ref").stepUp(); refChanged($("ref").value); });
$("xt").addEventListener("change", () => putSettings({ x_target: Number($("xt").value) }));

async function loadInfo() {
  info = await (await fetch("/api/info", { cache: "no-store" })).json();
  $("plant").textContent = info.plant;
  const drops = $("drops");
  drops.textContent = "";
  for (const h of info.drop_heights) {
    const b = document.createElement("button");
    b.dataset.drop = h;
    b.textContent = `${h} m`;
    b.addEventListener("click", () => putSettings({ drop_height: h }));
    drops.appendChild(b);
  }
  $("ref").min = info.reference_min; $("ref").max = info.reference_max;
  $("xt").min = -info.x_target_max; $("xt").max = info.x_target_max;
  for (const b of document.querySelectorAll("[data-mode]")) {
    b.disabled = !info.modes.includes(b.dataset.mode);
  }
  $("xrow").classList.toggle("hidden", info.x_target_max <= 0);
}

function render(m) {
  const firstFrame = last === null;
  last = m;
  $("state").textContent = m.attract ? `${m.state} (demo)` : m.state;
  $("state").className = `state ${m.state}`;
  $("bounces").textContent = m.bounces;
  $("awaiting").classList.toggle("hidden", !m.awaiting_pin);
  const allowed = new Set(m.allowed);
  for (const b of document.querySelectorAll("[data-action]")) {
    b.disabled = !allowed.has(b.dataset.action);
  }
  const idle = m.state === "idle";
  for (const b of document.querySelectorAll("[data-drop]")) {
    b.classList.toggle("selected", Number(b.dataset.drop) === m.drop_height);
    b.disabled = !idle;
  }
  for (const b of document.querySelectorAll("[data-mode]")) {
    b.classList.toggle("selected", b.dataset.mode === m.mode);
    if (info) b.disabled = !idle || !info.modes.includes(b.dataset.mode);
  }
  if (firstFrame || (refTimer === null && document.activeElement !== $("ref"))) {
    $("ref").value = m.reference_height;
    $("ref-value").textContent = `${fmt(m.reference_height)} m`;
  }
  $("ref-now").textContent = fmt(m.reference_height);
  $("apexes").textContent = m.last_apexes.length
    ? m.last_apexes.slice(-6).map((a) => fmt(a)).join("  ") : "–";
  const ul = $("faults");
  ul.textContent = "";
  if (!m.faults.length) {
    const li = document.createElement("li"); li.className = "dim"; li.textContent = "none";
    ul.appendChild(li);
  }
  for (const f of m.faults) {
    const li = document.createElement("li");
    li.className = f.severity;
    li.textContent = `${f.severity}: ${f.message} (${f.code})`;
    ul.appendChild(li);
  }
}

function onStatus(connected) {
  if (connected) checkPins();
  $("link").textContent = connected ? "station connected" : "station unreachable – retrying";
  $("link").style.color = connected ? "var(--ok)" : "var(--bad)";
  if (connected) loadInfo().catch(() => {});
}

showLogin();
telemetry(render, onStatus);
