// The day log on the booth's pages (GET /api/day). On the operator page: the "Today"
// card (runs, bounces, longest streak, how runs ended, faults) and the CSV of the runs.
// On the kiosk: "today: N bounces, longest streak M" while the demo runs or the station is
// idle. A station without a day log answers 404: then nothing is shown.
//
// Load it after common.js and before the page's own script: it taps the page's telemetry
// (the one connection the page opens) to refresh the moment a run ends and to know, on the
// kiosk, when it is idle or in attract mode; otherwise it refreshes every 30 s.
"use strict";

const DAY_REFRESH_MS = 30000;
const dayTaps = [];

// Every telemetry message reaches the taps before the page's own handler.
(function tapTelemetry() {
  const open = telemetry;
  telemetry = (onMessage, onStatus) => open((m) => {
    for (const tap of dayTaps) {
      try { tap(m); } catch (e) { /* a tap never stops the page's own handler */ }
    }
    onMessage(m);
  }, onStatus);
})();

// A run ended (the station left "bouncing"): call `then` once the day log has it.
function onRunEnded(then) {
  let was = null;
  dayTaps.push((m) => {
    if (was === "bouncing" && m.state !== "bouncing") setTimeout(then, 1500);
    was = m.state;
  });
}

// GET /api/day: the summary, or null when the station keeps no day log (404).
async function fetchDay() {
  const r = await fetch("/api/day", { cache: "no-store" });
  if (r.status === 404) return null;
  if (!r.ok) throw new Error(`day log: ${r.status}`);
  return r.json();
}

const ENDED_WORDS = { stopped: "stopped", lost: "ball lost", fault: "fault",
                      estop: "e-stop", idle: "ended" };

function endedText(ended) {
  const parts = Object.entries(ended || {}).filter(([, n]) => n > 0)
    .map(([k, n]) => `${n} ${ENDED_WORDS[k] || k}`);
  return parts.length ? parts.join(", ") : "–";
}

function faultsText(faults) {
  const parts = Object.entries(faults || {}).map(([code, n]) => `${code} ×${n}`);
  return parts.length ? parts.join(", ") : "none";
}

function uptimeText(s) {
  if (!isFinite(s)) return "–";
  const h = Math.floor(s / 3600), m = Math.floor((s % 3600) / 60);
  return h ? `${h} h ${m} min` : `${m} min`;
}

// ---- the operator page ---------------------------------------------------------------
function operatorDay() {
  const card = document.getElementById("today");
  if (!card) return;
  const set = (id, text) => { document.getElementById(id).textContent = text; };
  async function refresh() {
    let d;
    try { d = await fetchDay(); } catch (e) { return; } // shown again by the next refresh
    card.classList.toggle("hidden", d === null);
    if (d === null) return;
    set("today-date", d.date);
    set("today-runs", d.runs);
    set("today-bounces", d.bounces);
    set("today-streak", d.longest_streak);
    set("today-ended", endedText(d.ended));
    set("today-faults", faultsText(d.faults));
    set("today-uptime", uptimeText(d.uptime_s));
  }
  refresh();
  setInterval(refresh, DAY_REFRESH_MS);
  onRunEnded(refresh);
}

// ---- the kiosk -----------------------------------------------------------------------
function kioskDay() {
  const counter = document.getElementById("counter");
  if (!counter) return;
  const line = document.createElement("div");
  line.id = "kiosk-today";
  line.className = "hidden";
  counter.appendChild(line);
  let day = null;
  let quiet = false; // attract mode or idle: the line may show
  const draw = () => {
    line.textContent = day
      ? `today: ${day.bounces} bounces, longest streak ${day.longest_streak}` : "";
    line.classList.toggle("hidden", !(day && quiet));
  };
  async function refresh() {
    try { day = await fetchDay(); } catch (e) { return; }
    draw();
  }
  dayTaps.push((m) => {
    const q = !!m.attract || m.state === "idle";
    if (q !== quiet) { quiet = q; draw(); }
  });
  refresh();
  setInterval(refresh, DAY_REFRESH_MS);
  onRunEnded(refresh);
}

if (document.body.classList.contains("kiosk")) kioskDay();
else operatorDay();
