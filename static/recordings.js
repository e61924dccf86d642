// The flight recorder on the operator page.
//
// On the live station: the day's black-box files (GET /api/recordings, newest first), each
// with one "Watch" button that opens it in a replay station (POST /api/replays) in a new
// tab. A new tab, not this one: on the tablet the live station's page, with its E-STOP,
// stays open one tab away while the replay is watched. A station that does not record
// answers 404: then the list is hidden.
//
// On a replay station (GET /api/replay answers 200): a "REPLAY of <file>, controls off"
// banner, the station's controls hidden, and Pause / Resume / Step with the replay's time.
"use strict";

const REC_REFRESH_MS = 30000;
const REPLAY_POLL_MS = 500;
const BLACK_BOX_AFTER_MS = 7000; // a black-box file is written 5 s after its event

const REASON_WORDS = { lost: "ball lost", estop: "e-stop" };

// A black-box file's reason in plain words: "ball lost", "e-stop" or the fault's code.
function reasonText(reason) {
  return REASON_WORDS[reason] || (reason ? `fault ${reason}` : "unknown");
}

function timeText(iso) {
  if (!iso) return "–";
  const [date, time] = iso.split("T");
  return `${time} (${date})`;
}

function sizeText(bytes) {
  return bytes >= 1e6 ? `${(bytes / 1e6).toFixed(1)} MB` : `${Math.ceil(bytes / 1e3)} kB`;
}

async function postJson(path, body) {
  const headers = { "Content-Type": "application/json" };
  const token = sessionStorage.getItem("tflex-token");
  if (token) headers.Authorization = `Bearer ${token}`;
  const r = await fetch(path, { method: "POST", headers, body: JSON.stringify(body || {}) });
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (!r.ok) {
    const d = data && data.detail;
    const err = new Error(Array.isArray(d) ? d.map((x) => x.msg).join("; ") : (d || r.statusText));
    err.status = r.status;
    throw err;
  }
  return data;
}

// ---- the live station: the black-box files ---------------------------------------------
function liveRecordings() {
  const card = document.getElementById("recordings");
  if (!card) return;
  const list = document.getElementById("recordings-list");
  const message = document.getElementById("recordings-message");
  const say = (text) => { message.textContent = text || ""; };

  async function watch(name, button) {
    if (!sessionStorage.getItem("tflex-token")) {
      say("Log in first: a replay is opened by the operator.");
      return;
    }
    // The tab is opened in the touch itself (a tab opened after the answer would be
    // blocked as a pop-up) and shows the replay once its station listens.
    const tab = window.open("", "_blank");
    if (tab) tab.document.title = `starting the replay of ${name}…`;
    button.disabled = true;
    say(`Starting the replay of ${name}…`);
    try {
      const out = await postJson("/api/replays", { name });
      const live = `${location.origin}/operator`;
      const url = `${out.operator}#live=${encodeURIComponent(live)}`;
      if (tab) tab.location.href = url;
      else location.href = url;
      say(`The replay of ${name} is open in its own tab; this tab is the live station.`);
    } catch (e) {
      if (tab) tab.close();
      say(e.status === 401 ? "Log in first: a replay is opened by the operator." : e.message);
    } finally {
      button.disabled = false;
    }
  }

  function draw(files) {
    list.textContent = "";
    if (!files.length) {
      const li = document.createElement("li");
      li.className = "dim";
      li.textContent = "none today: a file is kept on every lost ball, fault and e-stop";
      list.appendChild(li);
    }
    for (const f of files) {
      const li = document.createElement("li");
      li.dataset.name = f.name;
      const what = document.createElement("span");
      what.className = "rec-what";
      const reason = document.createElement("strong");
      reason.textContent = reasonText(f.reason);
      const when = document.createElement("span");
      when.className = "dim";
      when.textContent = ` at ${timeText(f.time)} · ${sizeText(f.bytes)}`;
      what.append(reason, when);
      const b = document.createElement("button");
      b.className = "watch";
      b.textContent = "Watch";
      b.setAttribute("aria-label", `watch the replay of ${f.name}`);
      b.addEventListener("click", () => watch(f.name, b));
      li.append(what, b);
      list.appendChild(li);
    }
  }

  async function refresh() {
    let r;
    try { r = await fetch("/api/recordings", { cache: "no-store" }); } catch (e) { return; }
    card.classList.toggle("hidden", r.status === 404);
    if (r.ok) draw(await r.json());
  }
  refresh();
  setInterval(refresh, REC_REFRESH_MS);
  if (typeof onRunEnded === "function") onRunEnded(() => setTimeout(refresh, BLACK_BOX_AFTER_MS));
}

// ---- a replay station: banner and pause / step ---------------------------------------
function replayControls(first) {
  document.body.classList.add("replay");
  const banner = document.createElement("section");
  banner.id = "replay";
  banner.className = "card";
  banner.setAttribute("role", "status");
  banner.innerHTML = `
    <div class="replay-title">REPLAY of <span id="replay-file"></span>, controls off</div>
    <div class="dim">What this page and the kiosk show is the recording, not the robot.
      The live station's controls and its E-STOP are on its own page<span
      id="replay-back"></span>.</div>
    <div class="row replay-row">
      <button id="replay-pause" class="primary">Pause</button>
      <button id="replay-step" disabled>Step 1 ms</button>
      <div><div class="dim">replay time</div><div id="replay-time" class="big">–</div></div>
    </div>
    <div id="replay-message"></div>`;
  const header = document.querySelector(".op header");
  header.after(banner);
  const $r = (id) => document.getElementById(id);
  $r("replay-file").textContent = first.file;
  const live = new URLSearchParams(location.hash.slice(1)).get("live");
  if (live && /^https?:\/\//.test(live)) {
    const a = document.createElement("a");
    a.href = live;
    a.textContent = "back to the live station";
    $r("replay-back").append(": ", a);
  }
  let paused = first.paused;

  function draw(s) {
    paused = s.paused;
    $r("replay-pause").textContent = s.paused ? "Resume" : "Pause";
    $r("replay-step").disabled = !s.paused || s.ended;
    const speed = s.speed === 1 ? "" : ` at ${s.speed}×`;
    $r("replay-time").textContent =
      `${fmt(s.t, 3)} s${speed}${s.ended ? " · ended" : s.paused ? " · paused" : ""}`;
  }
  async function act(path, body) {
    try {
      draw(await postJson(path, body));
      $r("replay-message").textContent = "";
    } catch (e) { $r("replay-message").textContent = e.message; }
  }
  $r("replay-pause").addEventListener("click", () => act("/api/replay/pause", { paused: !paused }));
  $r("replay-step").addEventListener("click", () => act("/api/replay/step"));
  async function poll() {
    try {
      const r = await fetch("/api/replay", { cache: "no-store" });
      if (r.ok) draw(await r.json());
    } catch (e) { /* the next poll */ }
  }
  draw(first);
  setInterval(poll, REPLAY_POLL_MS);
}

(async function start() {
  let r = null;
  try { r = await fetch("/api/replay", { cache: "no-store" }); } catch (e) { r = null; }
  if (r && r.ok) replayControls(await r.json());
  else liveRecordings();
})();
