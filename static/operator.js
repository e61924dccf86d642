// The operator's tablet page: login, settings, actions, live state. Buttons the current
// state does not allow are disabled (the server refuses them with 409 anyway); each state
// says in words what comes next. While attract mode's demo runs, one button hands over;
// while the station is unreachable, every control says so and E-STOP points to the
// robot's hardware e-stop; a session the station no longer knows (it restarted) shows
// the login at once.
"use strict";

let token = sessionStorage.getItem("tflex-token");
let info = null;
let last = null;
let down = false;
let bootId = null;
let refTimer = null;
let xtTimer = null;
let lockTimer = null;
let lockedUntil = 0; // performance.now() until which new logins are refused
const $ = (id) => document.getElementById(id);

const ESTOP_LIVE = "E-STOP";
const ESTOP_DOWN = "E-STOP cannot reach the station: use the hardware e-stop on the robot";

function say(text, ok = false) {
  $("message").textContent = text || "";
  $("message").style.color = ok ? "var(--dim)" : "var(--warn)";
}

async function api(method, path, body) {
  const headers = { "Content-Type": "application/json" };
  if (token) headers.Authorization = `Bearer ${token}`;
  let r;
  try {
    r = await fetch(path, { method, headers, body: body ? JSON.stringify(body) : undefined });
  } catch (e) {
    throw new Error("the station cannot be reached");
  }
  let data = null;
  try { data = await r.json(); } catch (e) { data = null; }
  if (r.status === 401 && path !== "/api/login") { sessionGone(); }
  if (!r.ok) {
    const d = data && data.detail;
    const text = Array.isArray(d) ? d.map((x) => x.msg).join("; ") : (d || r.statusText);
    const err = new Error(text);
    err.status = r.status;
    err.retryAfter = Number(r.headers.get("Retry-After") || 0);
    throw err;
  }
  return data;
}

function showLogin() {
  $("login").classList.toggle("hidden", !!token);
  $("controls").classList.toggle("hidden", !token);
  $("estop-bar").classList.toggle("hidden", !token);
  document.body.classList.toggle("logged-in", !!token);
  if (!token) showPinWarning(0, 0);
  if (last) render(last);
}

// The station no longer knows this page's session: it restarted (a new PIN unless
// TFLEX_OPERATOR_PIN fixes it) or the session expired. The login shows at once.
function sessionGone() {
  if (!token) return;
  token = null;
  sessionStorage.removeItem("tflex-token");
  showLogin();
  loginMessage("Your login has ended (the station restarted or the session expired). " +
    "Enter the PIN again: it is shown where the station was started.");
  $("pin").focus();
}

function loginMessage(text) {
  $("login-message").textContent = text;
}

// Too many wrong PINs: the wait counts down each second, and the login stays off until then.
function lockLogin(seconds, what) {
  lockedUntil = performance.now() + seconds * 1000;
  clearInterval(lockTimer);
  const tick = () => {
    const left = Math.ceil((lockedUntil - performance.now()) / 1000);
    $("login-button").disabled = left > 0;
    if (left > 0) {
      loginMessage(`${what}: try again in ${left} s.`);
    } else {
      loginMessage("You can try the PIN again now.");
      clearInterval(lockTimer);
    }
  };
  tick();
  lockTimer = setInterval(tick, 1000);
}

// Someone guessing the PIN: the station counts wrong PINs from every address.
let warnLockedUntil = 0;
let warnWrong = 0;
function showPinWarning(wrong, lockedFor) {
  warnWrong = wrong;
  warnLockedUntil = performance.now() + lockedFor * 1000;
  drawPinWarning();
}
function drawPinWarning() {
  const w = $("pin-warning");
  let text = "";
  const left = Math.ceil((warnLockedUntil - performance.now()) / 1000);
  if (warnWrong > 0) text = `${warnWrong} wrong PIN${warnWrong === 1 ? "" : "s"} in the last hour`;
  if (left > 0) text += `; new logins refused for ${left} s`;
  w.textContent = text;
  w.classList.toggle("hidden", !text);
}
setInterval(drawPinWarning, 1000);

async function checkSession() {
  if (!token) return;
  try {
    const r = await api("GET", "/api/session");
    showPinWarning(r.wrong_pins_last_hour, r.logins_locked_for_s);
  } catch (e) { /* a 401 shows the login; anything else, the next check */ }
}
setInterval(checkSession, 15000);

$("login-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const pin = $("pin").value;
  $("pin").value = "";
  if (performance.now() < lockedUntil) return;
  try {
    const out = await api("POST", "/api/login", { pin });
    token = out.token;
    sessionStorage.setItem("tflex-token", token);
    loginMessage("");
    showLogin();
    showPinWarning(out.wrong_pins_last_hour || 0, 0);
  } catch (e) {
    if (e.status === 429 && e.retryAfter > 0) {
      lockLogin(e.retryAfter, "Too many wrong PINs");
    } else if (e.status === 401) {
      loginMessage("Wrong PIN. Try again.");
    } else {
      loginMessage(e.message);
    }
    $("pin").focus();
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
$("takeover").addEventListener("click", async () => {
  try {
    const out = await api("POST", "/api/stop");
    say(`demo stopped: ${out.state}, your settings are back`, true);
  } catch (e) { say(e.message); }
});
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
$("xt").addEventListener("input", () => {
  const v = $("xt").value;
  $("xt-value").textContent = `${fmt(v)} m`;
  clearTimeout(xtTimer);
  xtTimer = setTimeout(async () => {
    await putSettings({ x_target: Number(v) });
    xtTimer = null;
  }, 250);
});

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
  if (last) render(last);
}

// What comes next in each state, in words: the one or two actions that lead on.
function nextStep(m) {
  const robot = info && !info.can_drop_ball;
  if (down) return "Station unreachable: nothing here can act. If the robot must stop, " +
    "use the hardware e-stop on the robot.";
  if (m.attract) return "Demo running: press “Stop the demo and take over”.";
  switch (m.state) {
    case "idle": {
      const demo = m.next_demo_s === null || m.next_demo_s === undefined ? ""
        : ` A demo starts in ${Math.ceil(m.next_demo_s)} s unless you act.`;
      return `Idle: choose the mode and heights, then Arm.${demo}`;
    }
    case "armed":
      return m.awaiting_pin || robot
        ? "Armed: pull the tube's pin to drop the ball, or Stop."
        : "Armed: press Drop to release the ball, or Stop.";
    case "bouncing":
      return "Bouncing: the reference can change now. Stop ends the run.";
    case "lost":
      return robot ? "Ball lost: pick it up, then Reset."
        : "Ball lost: press Reset (the simulator places a new ball).";
    case "stopped":
      return robot ? "Stopped: take the ball off the platform, then Reset to return to idle."
        : "Stopped: press Reset to return to idle; then mode and drop height can change.";
    case "fault":
      return "Fault: read it below, clear its cause, then Reset.";
    case "estop":
      return "E-stop: make the robot safe, then Reset.";
    default:
      return "";
  }
}

const SUGGESTED = { idle: "arm", armed: "drop", bouncing: "stop", lost: "reset",
  stopped: "reset", fault: "reset", estop: "reset" };

function render(m) {
  const firstFrame = last === null;
  last = m;
  const demo = m.attract && !down;
  $("state").textContent = down ? "station unreachable" : (demo ? "demo running" : m.state);
  $("state").className = `state ${down ? "down" : m.state}`;
  $("next").textContent = nextStep(m);
  $("bounces").textContent = m.bounces;
  $("awaiting").classList.toggle("hidden", !m.awaiting_pin || down);
  $("down").classList.toggle("hidden", !down);
  $("demo").classList.toggle("hidden", !demo || !token);
  $("takeover").disabled = !demo;
  document.body.classList.toggle("station-down", down);
  const allowed = new Set(down || demo ? [] : m.allowed);
  for (const b of document.querySelectorAll("[data-action]")) {
    if (b.id === "estop") continue;
    b.disabled = !allowed.has(b.dataset.action);
    b.classList.toggle("suggested", !b.disabled && SUGGESTED[m.state] === b.dataset.action);
  }
  $("estop").textContent = down ? ESTOP_DOWN : ESTOP_LIVE;
  $("estop").classList.toggle("unreachable", down);
  const idle = m.state === "idle" && !down && !demo;
  for (const b of document.querySelectorAll("[data-drop]")) {
    b.classList.toggle("selected", Number(b.dataset.drop) === m.drop_height);
    b.disabled = !idle;
  }
  for (const b of document.querySelectorAll("[data-mode]")) {
    b.classList.toggle("selected", b.dataset.mode === m.mode);
    b.disabled = !idle || (info !== null && !info.modes.includes(b.dataset.mode));
  }
  for (const id of ["ref", "ref-down", "ref-up", "xt"]) $(id).disabled = down || demo;
  if (firstFrame || (refTimer === null && document.activeElement !== $("ref"))) {
    $("ref").value = m.reference_height;
    $("ref-value").textContent = `${fmt(m.reference_height)} m`;
  }
  // the landing target: in 2D only, showing the station's value (another device's too)
  $("xrow").classList.toggle("hidden", m.mode !== "2d" || !info || info.x_target_max <= 0);
  if (xtTimer === null && document.activeElement !== $("xt")) {
    $("xt").value = m.x_target;
    $("xt-value").textContent = `${fmt(m.x_target)} m`;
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

function onMessage(m) {
  // a new station start (boot id): this page's session is likely gone, check at once
  if (bootId !== null && m.boot_id !== bootId) checkSession();
  bootId = m.boot_id;
  render(m);
}

function onStatus(connected) {
  down = !connected;
  $("link").textContent = connected ? "station connected" : "station unreachable – retrying";
  $("link").style.color = connected ? "var(--ok)" : "var(--bad)";
  if (connected) { checkSession(); loadInfo().catch(() => {}); }
  if (last) render(last);
  else if (!connected) {
    $("state").textContent = "station unreachable";
    $("state").className = "state down";
    $("down").classList.remove("hidden");
    $("estop").textContent = ESTOP_DOWN;
  }
}

showLogin();
telemetry(onMessage, onStatus);
