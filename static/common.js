// Shared by the kiosk and operator pages: the telemetry WebSocket with reconnection.
// Reconnection uses timers only (no focus or visibility needed), so a kiosk window that
// lost focus still comes back after a station restart. Each message is acknowledged once
// handled (?ack=1): the station then sends the newest state when the page is ready for
// it, and a page busy rendering never reads a backlog.
"use strict";

function telemetry(onMessage, onStatus) {
  let ws = null;
  let delay = 250;
  let lastMessage = 0;
  let everConnected = false;
  function connect() {
    const proto = location.protocol === "https:" ? "wss" : "ws";
    const sock = new WebSocket(`${proto}://${location.host}/api/telemetry?ack=1`);
    ws = sock;
    sock.onopen = () => {
      delay = 250;
      onStatus(true, everConnected);
      everConnected = true;
    };
    sock.onmessage = (ev) => {
      lastMessage = performance.now();
      const m = JSON.parse(ev.data);
      try {
        onMessage(m);
      } finally {
        if (sock.readyState === WebSocket.OPEN && m.n !== undefined) sock.send(String(m.n));
      }
    };
    sock.onclose = () => {
      onStatus(false, everConnected);
      setTimeout(connect, delay);
      delay = Math.min(delay * 2, 2000);
    };
    sock.onerror = () => sock.close();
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
