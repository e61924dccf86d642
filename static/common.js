// Shared by the kiosk and operator pages: the telemetry WebSocket with reconnection.
// Reconnection uses timers only (no focus or visibility needed), so a kiosk window that
// lost focus still comes back after a station restart.
"use strict";

function telemetry(onMessage, onStatus) {
  let ws = null;
  let delay = 250;
  let lastMessage = 0;
  let everConnected = false;
  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    ws = new WebSocket(`${proto}://${location.host}/api/telemetry`);
    ws.onopen = () => {
      delay = 250;
      onStatus(true, everConnected);
      everConnected = true;
    };
    ws.onmessage = (ev) => {
      lastMessage = performance.now();
      onMessage(JSON.parse(ev.data));
    };
    ws.onclose = () => {
      onStatus(false, everConnected);
      setTimeout(connect, delay);
      delay = Math.min(delay * 2, 2000);
    };
    ws.onerror = () => ws.close();
  }
  // A connection silent for 10 s (server frozen, network cut) is closed and retried; the
  // margin covers a page whose main thread is busy software-rendering the scene.
  setInterval(() => {
    if (ws && ws.readyState === WebSocket.OPEN && performance.now() - lastMessage > 10000) {
      ws.close();
    }
  }, 1000);
  connect();
}

function fmt(x, digits = 2) {
  return x === null || x === undefined || !isFinite(x) ? "–" : Number(x).toFixed(digits);
}
