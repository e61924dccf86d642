"""Benchmark of the live station under booth load.

``python -m benchmarks.station_loop [--minutes 5] [--plant lumped] [--rate 20] [--floor]``

This process runs the station as ``tflex serve`` does (loop process with SCHED_FIFO when
permitted and the CPUs held out of deep idle states, the server process's threads at
``server_priority`` below it, FastAPI, viser, attract mode keeping the ball bouncing). A
second process plays the booth with normal scheduling at niceness ``--booth-nice`` (10,
as the kiosk unit runs Chromium): Debian's chromium (through Playwright) with the kiosk
page and a logged-in operator page open, and ``--rate`` API requests per second (status,
info, and a reference change every tenth); a third process, scheduled as the server is
(a client on another machine does not share the booth PC's CPU; ``--ws-normal``: among
the booth's load at the server's niceness), times the telemetry over a WebSocket.
Printed at the end:

- loop period p50 / p99 / max over the measured window, late ticks, scheduling;
- telemetry latency: event (stamped by the loop when it happens) to its arrival at the
  WebSocket client, and the age of the state snapshot at arrival; p50 / p99 / max;
- API request latency and errors;
- with ``--floor``, the periods of an empty 1 kHz loop run beside the station just below
  its priority: what the machine does to any loop;
- the host's steal time per CPU over the window (on a VM: the time its CPUs were given
  to other guests);
- the station's p99 and max period beside the floor's, their differences (issue 17's
  targets: +0.1 ms and +1 ms) and the longest compute of a tick; where a tick's time
  goes (requests, read, sensing, detection, planning, guard, command, publish; p50, p99,
  max); how the loop process holds its memory (locked, the collector);
- the resident memory of the server, the loop process and the browser over the window
  (start, end, slope in MB/h after the first 60 s, while the buffers fill), whether the
  telemetry still flows at the end on the window's one connection, and the kiosk's own
  buffers at the end.

The API load keeps the ball bouncing as an operator would (arm and drop again when it is
not bouncing): attract mode waits while an operator acts.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import functools
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks._common import latency

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


# ---- the booth side (child process) ------------------------------------------------
def _ws_client(url: str, stop: threading.Event, out: dict[str, list[float]]) -> None:
    from websockets.sync.client import connect

    ws_url = url.replace("http://", "ws://") + "/api/telemetry"
    with connect(ws_url, max_size=None) as ws:
        first = True
        while not stop.is_set():
            msg = json.loads(ws.recv(timeout=5))
            now = time.time()
            out["snapshot_age_ms"].append((now - msg["wall_time"]) * 1e3)
            out["server_ms"].append((msg["sent_time"] - msg["wall_time"]) * 1e3)
            out["transit_ms"].append((now - msg["sent_time"]) * 1e3)
            if first:  # the first message repeats recent events for a new client
                first = False
                continue
            for ev in msg["events"]:
                if ev.get("kind") == "impact":
                    out["impacts"].append(now)
                if "wall_time" in ev:
                    out["event_ms"].append((now - ev["wall_time"]) * 1e3)
            out["messages"].append(now)


def _http_load(
    url: str, token: str, rate: float, stop: threading.Event, out: dict[str, Any]
) -> None:
    import httpx

    h = {"Authorization": f"Bearer {token}"}
    period = 1.0 / rate
    k = 0
    t_next = time.monotonic()
    with httpx.Client(base_url=url, timeout=5.0) as c:
        while not stop.is_set():
            t0 = time.perf_counter()
            try:
                if k % 10 == 9:
                    ref = 0.5 if (k // 10) % 2 else 0.6
                    r = c.put("/api/settings", headers=h, json={"reference_height": ref})
                elif k % 10 == 4:
                    r = c.get("/api/info")
                else:
                    r = c.get("/api/status")
                    if r.status_code == 200:
                        _keep_bouncing(c, h, r.json(), out)
                out["codes"][r.status_code] = out["codes"].get(r.status_code, 0) + 1
            except httpx.HTTPError as exc:
                out["errors"].append(str(exc))
            out["latency_ms"].append((time.perf_counter() - t0) * 1e3)
            k += 1
            t_next += period
            time.sleep(max(0.0, t_next - time.monotonic()))


def _keep_bouncing(c: Any, h: dict[str, str], status: dict[str, Any], out: dict[str, Any]) -> None:
    """The operator drops the ball again whenever it is not bouncing: attract mode waits
    while an operator acts, and the load's reference changes are an operator's. The
    faults and states that stopped the bouncing are counted (``out["stopped_by"]``)."""
    state = status["state"]
    steps = {"idle": ("arm", "drop"), "armed": ("drop",)}.get(state)
    if state in ("lost", "stopped", "fault", "estop"):
        steps = ("reset", "arm", "drop")
        why = out.setdefault("stopped_by", {})
        for key in [state, *(f["code"] for f in status.get("faults", ()))]:
            why[key] = why.get(key, 0) + 1
    for action in steps or ():
        r = c.post(f"/api/{action}", headers=h)
        out["codes"][r.status_code] = out["codes"].get(r.status_code, 0) + 1
    if steps:
        out["drops"] = out.get("drops", 0) + 1


def _hold_nice(stop: threading.Event, target: int) -> None:
    """Keep every thread of this process's descendants (the browser) at ``target``.
    Run as root, chromium raises its GPU process to -8; the kiosk unit's unprivileged
    user cannot, so the benchmark puts it back where the booth has it."""
    me = os.getpid()
    while not stop.is_set():
        for task in Path("/proc").glob("[0-9]*/task/[0-9]*"):
            try:
                stat = (task / "stat").read_text()
                ppid = int(stat.rsplit(")", 1)[1].split()[1])
                nice = int(stat.rsplit(")", 1)[1].split()[16])
                if nice < target and _descends_from(int(task.parent.parent.name), me, ppid):
                    os.setpriority(os.PRIO_PROCESS, int(task.name), target)
            except (OSError, ValueError, IndexError):
                continue
        stop.wait(1.0)


def _descends_from(pid: int, ancestor: int, ppid: int) -> bool:
    while ppid > 1:
        if ppid == ancestor or pid == ancestor:
            return True
        try:
            stat = Path(f"/proc/{ppid}/stat").read_text()
        except OSError:
            return False
        pid, ppid = ppid, int(stat.rsplit(")", 1)[1].split()[1])
    return False


def booth_client(url: str, pin: str, seconds: float, rate: float, role: str) -> None:
    """One side of the booth: ``pages`` (chromium with the kiosk and a logged-in operator
    page, and the API load) or ``ws`` (the telemetry timing client, a process of its own
    so that nothing else in it delays the arrival times). Prints READY, waits for GO on
    stdin, runs ``seconds``, prints one RESULT line of JSON."""
    import httpx

    token = httpx.post(f"{url}/api/login", json={"pin": pin}).json()["token"]
    pw = ctx = None
    stop = threading.Event()
    if role == "pages":
        from playwright.sync_api import sync_playwright

        threading.Thread(target=_hold_nice, args=(stop, os.nice(0)), daemon=True).start()

        pw = sync_playwright().start()
        ctx = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        kiosk = ctx.new_page(viewport={"width": 1280, "height": 720})
        kiosk.goto(f"{url}/kiosk")
        kiosk.frame_locator("#scene").locator("canvas").first.wait_for(timeout=120_000)
        op = ctx.new_page(viewport={"width": 768, "height": 1024})
        op.goto(f"{url}/operator")
        op.fill("#pin", pin)
        op.click("#login-button")
        op.locator("#controls").wait_for(timeout=20_000)
    ws_out: dict[str, list[float]] = {
        "snapshot_age_ms": [],
        "event_ms": [],
        "messages": [],
        "impacts": [],
        "server_ms": [],
        "transit_ms": [],
    }
    http_out: dict[str, Any] = {"codes": {}, "errors": [], "latency_ms": []}
    if role == "ws":
        work = threading.Thread(target=_ws_client, args=(url, stop, ws_out), daemon=True)
    else:
        work = threading.Thread(
            target=_http_load, args=(url, token, rate, stop, http_out), daemon=True
        )
    print("READY", flush=True)
    sys.stdin.readline()  # GO
    work.start()
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        time.sleep(0.5)
    t_stop = time.time()
    stop.set()
    work.join(timeout=10)
    buffers = None
    if role == "pages":  # the kiosk's own buffers at the end (force trace, apex history)
        with contextlib.suppress(Exception):
            buffers = kiosk.evaluate(
                "({force: force.t.length, apexes: apexes.length, seen: apexesSeen,"
                " heap_mb: performance.memory ? performance.memory.usedJSHeapSize / 1048576"
                " : null})"
            )
    if ctx is not None and pw is not None:
        ctx.close()
        pw.stop()
    if role == "ws":
        msgs = ws_out["messages"]
        result: dict[str, Any] = {
            "telemetry_event_ms": latency(ws_out["event_ms"]),
            "telemetry_snapshot_age_ms": latency(ws_out["snapshot_age_ms"]),
            "impacts": len(ws_out["impacts"]),
            "server_ms": latency(ws_out["server_ms"]),
            "transit_ms": latency(ws_out["transit_ms"]),
            "telemetry_rate_hz": (len(msgs) - 1) / (msgs[-1] - msgs[0]) if len(msgs) > 1 else 0.0,
            # one connection for the whole window (a drop ends the client: no reconnect)
            "telemetry_last_message_s_before_end": t_stop - msgs[-1] if msgs else None,
            "telemetry_messages_last_10s": sum(1 for t in msgs if t > t_stop - 10.0),
        }
    else:
        result = {
            "http_latency_ms": latency(http_out["latency_ms"]),
            "http_codes": http_out["codes"],
            "http_errors": len(http_out["errors"]),
            "http_rate": len(http_out["latency_ms"]) / seconds,
            "operator_drops": http_out.get("drops", 0),
            "stopped_by": http_out.get("stopped_by", {}),
        }
        if buffers is not None:
            result["kiosk_buffers"] = buffers
    print("RESULT " + json.dumps(result), flush=True)


def _booth_side(nice: int) -> None:
    """A booth-side process (it inherits the station's scheduling): normal scheduling
    at the absolute niceness ``nice``."""
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    _set_nice(nice)


def _other_machine(policy: int, priority: int, nice: int) -> None:
    """A client on another machine does not share the booth PC's CPU: here it is
    scheduled as the station's server process is (``policy`` at ``priority``, or
    normal at ``nice``), so that the browser's rendering does not delay it."""
    if policy == os.SCHED_FIFO:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    else:
        _booth_side(nice)


def _set_nice(target: int) -> None:
    """Absolute niceness for a booth-side process (it inherits the station's)."""
    os.nice(target - os.nice(0))


# ---- the station side ----------------------------------------------------------------
def floor_loop(seconds: float, period_ns: int = 1_000_000) -> None:
    """The machine's floor: a 1 kHz loop that does nothing but keep its absolute
    deadlines, scheduled just below the station's loop, beside it. Its worst periods are
    what this machine does to any loop; the station's can be read against them. Prints
    READY, waits for GO, runs ``seconds``, prints one RESULT line of JSON."""
    print("READY", flush=True)
    sys.stdin.readline()  # GO
    n = int(seconds * 1e9 / period_ns)
    periods = np.zeros(n, dtype=np.int64)
    deadline = last = time.perf_counter_ns()
    for i in range(n):
        deadline += period_ns
        delay = deadline - time.perf_counter_ns()
        if delay > 0:
            time.sleep(delay / 1e9)
        now = time.perf_counter_ns()
        periods[i] = now - last
        last = now
    ms = (periods / 1e6).tolist()
    result = {"floor_period_ms": latency(ms), "floor_over_5ms": int((periods > 5_000_000).sum())}
    print("RESULT " + json.dumps(result), flush=True)


def _steal_ms() -> dict[str, float]:
    """Per CPU, the time the machine's host has run something else on it (``steal`` in
    /proc/stat, USER_HZ resolution), in ms; empty where it is not reported."""
    tick_ms = 1000.0 / os.sysconf("SC_CLK_TCK")
    out = {}
    with contextlib.suppress(OSError):
        for line in Path("/proc/stat").read_text().splitlines():
            f = line.split()
            if f[0].startswith("cpu") and f[0] != "cpu" and len(f) > 8:
                out[f[0]] = int(f[8]) * tick_ms
    return out


_Measured = tuple[Any, dict[str, Any], dict[str, float]]
"""Loop statistics, the booth clients' results, the host's steal time per CPU."""


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.station_loop", description=__doc__)
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--plant", default="lumped", choices=["lumped", "hexapod"])
    ap.add_argument("--rate", type=float, default=20.0, help="API requests per second")
    ap.add_argument("--no-browser", action="store_true", help="skip the chromium pages")
    ap.add_argument("--no-realtime", action="store_true", help="do not ask for SCHED_FIFO")
    ap.add_argument(
        "--no-idle-poll",
        action="store_true",
        help="leave the CPUs' idle states as the OS sets them (setting cpu_idle_poll off)",
    )
    ap.add_argument(
        "--floor",
        action="store_true",
        help="also run an empty 1 kHz loop just below the station's loop: what the "
        "machine does to any loop under the same load",
    )
    ap.add_argument(
        "--ws-normal",
        action="store_true",
        help="run the telemetry timing client with normal scheduling at the server's "
        "niceness (among the booth's load) instead of as the server is scheduled",
    )
    ap.add_argument(
        "--booth-nice",
        type=int,
        default=10,
        help="niceness of the booth side (browser, load): the kiosk unit runs Chromium at 10",
    )
    ap.add_argument("--client", help=argparse.SUPPRESS)  # URL: run the booth side
    ap.add_argument("--pin", help=argparse.SUPPRESS)
    ap.add_argument("--role", default="pages", help=argparse.SUPPRESS)
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    return ap


def _role_setup(role: str, args: argparse.Namespace, settings: Any, policy: int) -> Any:
    """How a booth client's process is scheduled. ws stands for a client on another
    machine, so it is scheduled as the server is (with --ws-normal: normally, at the
    server's niceness), not among the booth's browser load; the floor loop just below
    the station's loop, as it is scheduled."""
    if role == "floor":
        prio = settings.realtime_priority - 1
        return functools.partial(_other_machine, policy, prio, settings.process_nice)
    if role != "ws":
        return functools.partial(_booth_side, args.booth_nice)
    if args.ws_normal:
        return functools.partial(_booth_side, settings.process_nice)
    prio = settings.server_priority
    return functools.partial(_other_machine, policy, prio, settings.process_nice)


def _window(
    rt: Any,
    children: list[subprocess.Popen[str]],
    roles: list[str],
    result: dict[str, Any],
    seconds: float,
) -> tuple[Any, dict[str, float]]:
    """The measured window: the booth clients started together, the resident memory of
    the server, the loop process and the browser sampled throughout (``result["rss"]``);
    the loop's statistics and the host's steal time per CPU."""
    from benchmarks._station import RssSampler, pids_where

    for ch, role in zip(children, roles, strict=True):
        assert ch.stdout is not None
        while not (line := ch.stdout.readline()).startswith("READY"):
            if not line:  # it ended before it was ready (e.g. the browser's page timed out)
                raise RuntimeError(f"the {role} client ended before it was ready")
    me = os.getpid()
    pages = [ch.pid for ch, role in zip(children, roles, strict=True) if role == "pages"]
    rss = RssSampler(
        {
            "server": lambda: [me],
            "loop_process": lambda: pids_where(lambda c: "app.station.process" in c, me),
            "browser": lambda: [p for r in pages for p in pids_where(lambda c: "chromium" in c, r)],
        }
    )
    rt.reset_stats()
    steal0 = _steal_ms()
    for ch in children:
        assert ch.stdin is not None
        ch.stdin.write("GO\n")
        ch.stdin.flush()
    rss.start(seconds - 2.0)
    stats = None
    for ch in children:
        assert ch.stdout is not None
        for line in ch.stdout:
            if line.startswith("RESULT "):
                result.update(json.loads(line[7:]))
                # the window's end: the telemetry client's result (the browser may take
                # minutes to close on a loaded machine, and the floor has stopped)
                stats = stats if stats is not None else rt.period_stats()
    rss.stop()
    result["rss"] = rss.slopes()
    stats = stats if stats is not None else rt.period_stats()
    steal = {cpu: ms - steal0.get(cpu, 0.0) for cpu, ms in _steal_ms().items()}
    return stats, steal


def _measure(
    args: argparse.Namespace, seconds: float
) -> tuple[Any, dict[str, Any], dict[str, float]]:
    """The station with the booth load for ``seconds``: its loop statistics, the booth
    clients' results and the host's steal time per CPU."""
    from app.serve import (
        BackgroundServer,
        apply_process_nice,
        build_station,
        prepare_server_process,
    )
    from app.station.settings import StationSettings

    pin = f"{int.from_bytes(os.urandom(3), 'big') % 10**6:06d}"
    settings = StationSettings.without_env_file(
        plant=args.plant,
        operator_pin=pin,
        viser_host="127.0.0.1",
        viser_port=0,
        realtime=not args.no_realtime,
        cpu_idle_poll=not args.no_idle_poll,
        attract=True,
        attract_idle_s=1.0,  # keep the ball bouncing through the whole window
        attract_run_s=30.0,
    )
    nice = apply_process_nice(settings)  # as tflex serve does
    station = build_station(settings)
    prepare_server_process(settings)  # as tflex serve does
    server = BackgroundServer(station).start()
    rt = station.runtime
    print(f"station {server.url} ({args.plant}, {nice}); booth load for {args.minutes} min")
    base = [sys.executable, "-m", "benchmarks.station_loop", "--client", server.url, "--pin", pin]
    base += ["--minutes", str(args.minutes), "--rate", str(args.rate)]
    roles = ["ws", "http" if args.no_browser else "pages"]  # pages: browser + API load
    if args.floor:
        roles.append("floor")
    result: dict[str, Any] = {}
    children: list[subprocess.Popen[str]] = []
    try:
        policy = os.sched_getscheduler(0)
        for role in roles:
            setup = _role_setup(role, args, settings, policy)
            children.append(
                subprocess.Popen(
                    [*base, "--role", role],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    text=True,
                    preexec_fn=setup,
                )
            )
        stats, steal = _window(rt, children, roles, result, seconds)
        for ch in children:
            if ch.wait() != 0:
                print(f"booth client failed with status {ch.returncode}")
    finally:
        for ch in children:
            if ch.poll() is None:
                ch.kill()
        server.stop()
    return stats, result, steal


def _report(stats: Any, result: dict[str, Any], steal: dict[str, float]) -> None:
    print(f"loop scheduling: {stats.scheduling}")
    print(
        f"loop period over {stats.count} ticks: mean {stats.mean_ms:.4f} ms, "
        f"p50 {stats.p50_ms:.3f} ms, p99 {stats.p99_ms:.3f} ms, max {stats.max_ms:.3f} ms, "
        f"late ticks {stats.overruns}, tick compute p99 {stats.compute_p99_ms:.3f} ms"
    )
    for slow in stats.slow[-8:]:
        print(
            f"  slow tick at plant t={slow.plant_time:.3f} s ({slow.state}): "
            f"{slow.total_ms:.1f} ms (control {slow.tick_ms:.1f} ms), "
            f"{slow.gap_ms:.1f} ms after the previous one"
        )
    if result:
        ev, age = result["telemetry_event_ms"], result["telemetry_snapshot_age_ms"]
        print(
            f"telemetry {result['telemetry_rate_hz']:.1f} Hz; loop event -> WebSocket client: "
            f"p50 {ev.get('p50_ms', 0):.1f} ms, p99 {ev.get('p99_ms', 0):.1f} ms, "
            f"max {ev.get('max_ms', 0):.1f} ms (n={ev['n']}); state age at arrival p99 "
            f"{age.get('p99_ms', 0):.1f} ms"
        )
        srv, tr = result["server_ms"], result["transit_ms"]
        print(
            f"  of which: state age when sent p99 {srv.get('p99_ms', 0):.1f} ms (loop process "
            f"and server), send to arrival p99 {tr.get('p99_ms', 0):.1f} ms"
        )
        http = result["http_latency_ms"]
        print(
            f"API {result['http_rate']:.1f} req/s, codes {result['http_codes']}, "
            f"errors {result['http_errors']}, latency p99 {http.get('p99_ms', 0):.1f} ms"
        )
    print(f"impacts during the window (attract mode): {result.get('impacts', 0)}")
    if "floor_period_ms" in result:
        fl = result["floor_period_ms"]
        print(
            f"machine floor (empty 1 kHz loop just below the station's): p99 "
            f"{fl.get('p99_ms', 0):.3f} ms, max {fl.get('max_ms', 0):.3f} ms, "
            f"periods over 5 ms {result['floor_over_5ms']}"
        )
    if steal:
        shown = ", ".join(f"{cpu} {ms:.0f} ms" for cpu, ms in sorted(steal.items()))
        print(f"host steal during the window (the VM's CPUs given to others): {shown}")
    _report_ratio(stats, result)
    ok = stats.p99_ms <= 1.2 and stats.max_ms <= 5.0
    ok = ok and bool(result) and result["telemetry_event_ms"].get("p99_ms", 1e9) <= 50.0
    print(
        "targets (p99 <= 1.2 ms, max <= 5 ms, telemetry p99 <= 50 ms): "
        + ("met" if ok else "NOT met")
    )


def _report_ratio(stats: Any, result: dict[str, Any]) -> None:
    """The station beside the floor (issue 17's targets: max within 1 ms of the floor's,
    p99 within 0.1 ms, no tick computing over 1 ms), where the tick's time went, how the
    loop process holds its memory, and the resident memory's slopes."""
    fl = result.get("floor_period_ms", {})
    print(f"loop process memory: {getattr(stats, 'memory', '') or 'not reported'}")
    print("                      p99 (ms)   max (ms)")
    print(f"  station period      {stats.p99_ms:8.3f}   {stats.max_ms:8.3f}")
    if fl.get("n"):
        dp99, dmax = stats.p99_ms - fl["p99_ms"], stats.max_ms - fl["max_ms"]
        print(f"  floor period        {fl['p99_ms']:8.3f}   {fl['max_ms']:8.3f}")
        print(f"  station - floor     {dp99:+8.3f}   {dmax:+8.3f}   (targets +0.100, +1.000)")
    cmax = getattr(stats, "compute_max_ms", 0.0)
    print(f"  tick compute        {stats.compute_p99_ms:8.3f}   {cmax:8.3f}   (target max 1.000)")
    phases = getattr(stats, "phases", ())
    if phases:
        print("  where a tick's time goes (ms a tick; 0 where the block did not run):")
        print("    block          p50      p99      max")
        for ph in phases:
            print(f"    {ph.name:<10} {ph.p50_ms:8.3f} {ph.p99_ms:8.3f} {ph.max_ms:8.3f}")
    for name, r in result.get("rss", {}).items():
        if not r.get("n"):
            print(f"  RSS {name}: no samples")
            continue
        slope = r["slope_mb_per_h"]
        shown = "n/a" if slope is None else f"{slope:+.1f} MB/h"
        print(
            f"  RSS {name:<12} {r['start_mb']:7.1f} -> {r['end_mb']:7.1f} MB, slope {shown} "
            f"({r['n']} samples after the first 60 s)"
        )
    if "telemetry_messages_last_10s" in result:
        print(
            f"  telemetry at the end: {result['telemetry_messages_last_10s']} messages in the "
            f"last 10 s, the last {result['telemetry_last_message_s_before_end']:.2f} s "
            "before the end, on the window's one connection (no reconnect)"
        )
    if "operator_drops" in result:
        print(
            f"  the operator's drops (the ball kept bouncing): {result['operator_drops']}; "
            f"what had stopped it: {result.get('stopped_by') or 'nothing'}"
        )
    if "kiosk_buffers" in result:
        print(f"  kiosk buffers at the end: {result['kiosk_buffers']}")


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    seconds = args.minutes * 60.0
    if args.role == "floor":
        floor_loop(seconds)
        return 0
    if args.client:
        booth_client(args.client, args.pin, seconds, args.rate, args.role)
        return 0
    stats, result, steal = _measure(args, seconds)
    _report(stats, result, steal)
    if args.json:
        figures = {"loop": dataclasses.asdict(stats), "booth": result, "steal_ms": steal}
        Path(args.json).write_text(json.dumps(figures, indent=2, default=str) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
