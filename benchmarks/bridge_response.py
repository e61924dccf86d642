"""The bridge's response time: from a sample's arrival to its setpoint's departure.

``python -m benchmarks.bridge_response [--seconds 10] [--plant kinematic]`` starts a
virtual target in its own process (the real target is another machine), optionally a
fault relay in a third (5 % loss, 2 ms delay each way), and runs a station loop against
it: every batch read, a 50 ms setpoint horizon computed (a 1 Hz, 10 mm heave with its
twist, like a planned trajectory) and commanded. The response time is measured from the
kernel's receive timestamp of the datagram (SO_TIMESTAMPNS) to the return of the
setpoint's ``sendto``. Target: p99 <= 1 ms (issue 6).

The floor, measured in the same run: a bare UDP echo on the same socket class, a
datagram a millisecond from another process answered at once, from its kernel timestamp
to the return of the answer's ``sendto`` (what the machine costs any responder).
``--json FILE`` writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from app.bridge.client import BridgeStats, connect
from app.bridge.clock import REAL_CLOCK
from app.bridge.udp import StationSocket
from app.plant import FloatArray, SetpointHorizon
from app.realtime import request_fifo

ECHO_BYTES = (240, 660)
"""A one-sample SAMPLE_BATCH and a 13-setpoint SETPOINT_HORIZON datagram, in bytes."""


def spawn(code: str) -> tuple[subprocess.Popen[str], tuple[str, int]]:
    """A child Python running ``code`` that prints ``udp://HOST:PORT`` on stderr."""
    p = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, bufsize=1)
    assert p.stderr is not None
    line = p.stderr.readline()
    m = re.search(r"udp://([\d.]+):(\d+)", line)
    if not m:
        p.kill()
        raise RuntimeError(f"child did not report its address: {line!r}")
    return p, (m.group(1), int(m.group(2)))


def udp_floor(seconds: float) -> FloatArray:
    """The bare UDP echo's response times (s): a sender process, a datagram every ms,
    each answered at once from this one."""
    sock = StationSocket(("127.0.0.1", 0), REAL_CLOCK)
    h, p = sock.address
    n_in, n_out = ECHO_BYTES
    sender = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import socket, time\n"
            "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)\n"
            f"end = time.monotonic() + {seconds + 1.0}\n"
            "while time.monotonic() < end:\n"
            f"    s.sendto(bytes({n_in}), ({h!r}, {p}))\n"
            "    time.sleep(0.001)\n",
        ]
    )
    answer = bytes(n_out)
    out: list[float] = []
    try:
        end = time.monotonic() + seconds + 0.5
        t_measure = time.monotonic() + 0.5
        while time.monotonic() < end:
            got = sock.recv()
            if got is None:
                sock.wait(0.01)
                continue
            _, addr, arrival = got
            sock.send(answer, addr)
            if time.monotonic() >= t_measure:
                out.append((REAL_CLOCK.ns() - arrival) * 1e-9)
    finally:
        sender.terminate()
        sender.wait(5)
        sock.close()
    return np.array(out, dtype=float)


def run_case(
    target: tuple[str, int], seconds: float, warmup: float = 1.0
) -> tuple[BridgeStats, FloatArray, int]:
    """Drive the bridge for ``seconds``; returns its stats, the response times (s) and
    the number of loop iterations."""
    bp = connect(target)
    try:
        t_end = time.monotonic() + warmup + seconds
        t_measure = time.monotonic() + warmup
        measuring = False
        n = 0
        k = np.arange(1, 51)
        while time.monotonic() < t_end:
            b = bp.read()
            if not measuring and time.monotonic() >= t_measure:
                bp.clear_response_times()
                measuring = True
            if len(b) == 0:
                continue
            n += 1
            ts = b.t[-1] + bp.spec.tick * k
            w = 2 * np.pi
            pose = np.zeros((len(ts), 6))
            twist = np.zeros((len(ts), 6))
            pose[:, 2] = 0.01 * np.sin(w * ts)
            twist[:, 2] = 0.01 * w * np.cos(w * ts)
            bp.command(SetpointHorizon(ts, pose, twist))
        return bp.stats(), bp.response_times(), n
    finally:
        bp.close()


def run_bouncer(target: tuple[str, int], seconds: float) -> tuple[BridgeStats, FloatArray, int]:
    """The station's own loop (ControlLoop + Bouncer) bouncing a ball from 0.5 m on a
    simulation target: a setpoint departs whenever the bouncer issues a plan."""
    from app.bounce.bouncer import BounceParams, Bouncer
    from app.station.loop import ControlLoop

    bp = connect(target)
    try:
        loop = ControlLoop(bp, Bouncer(BounceParams(), bp.spec.limits, bp.spec.tick))
        loop.reset()
        loop.set_reference(0.5)
        loop.arm(0.5)
        loop.drop()
        bp.clear_response_times()
        n = 0
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            loop.step()
            n += 1
        return bp.stats(), bp.response_times(), n
    finally:
        bp.close()


def _figures(resp: FloatArray) -> dict[str, float | None]:
    if not len(resp):
        return {"n": 0, "p50_ms": None, "p90_ms": None, "p99_ms": None, "max_ms": None}
    p50, p90, p99 = np.percentile(resp, [50, 90, 99]) * 1e3
    return {
        "n": len(resp),
        "p50_ms": float(p50),
        "p90_ms": float(p90),
        "p99_ms": float(p99),
        "max_ms": float(resp.max() * 1e3),
    }


def _ms(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.3f} ms"


def _report(
    name: str, s: BridgeStats, resp: FloatArray, n: int, floor: FloatArray
) -> dict[str, Any]:
    f, fl = _figures(resp), _figures(floor)
    met = f["p99_ms"] is not None and f["p99_ms"] <= 1.0
    print(f"\n{name}")
    print(
        f"  arrival -> setpoint departure: n={f['n']}  p50 {_ms(f['p50_ms'])}  "
        f"p90 {_ms(f['p90_ms'])}  p99 {_ms(f['p99_ms'])}  max {_ms(f['max_ms'])}  "
        f"(target p99 <= 1 ms: {'met' if met else 'NOT met'})"
    )
    print(f"  floor, bare UDP echo:          p50 {_ms(fl['p50_ms'])}  p99 {_ms(fl['p99_ms'])}")
    lat = "n/a" if s.latency is None else f"{s.latency * 1e3:.3f} ms"
    print(
        f"  samples {s.samples_in}, batches lost {s.batches_lost} ({s.loss * 100:.2f} %), "
        f"reordered {s.reordered}, duplicates {s.duplicates}, garbage {s.garbage}, "
        f"watchdog trips {s.watchdog_trips}"
    )
    print(
        f"  latency (one way, last) {lat}, jitter {s.jitter * 1e3:.3f} ms, "
        f"target status {'|'.join(s.target_state)}, loop iterations {n}"
    )
    return {**f, "met": met, "loss": s.loss, "latency_s": s.latency, "iterations": n}


def _children(a: argparse.Namespace, other: int | None) -> dict[str, Any]:
    """Target, relay and the bouncer's target, each a process of its own, all started
    before this process asks for SCHED_FIFO (none inherits it)."""
    life = 3 * a.seconds + 30
    procs: list[subprocess.Popen[str]] = []
    out: dict[str, Any] = {"procs": procs}
    tproc, out["target"] = spawn(
        "from app.target import serve_target; "
        f"serve_target({a.plant!r}, '127.0.0.1', 0, duration={life}, "
        f"realtime_priority={other})"
    )
    procs.append(tproc)
    if not a.no_relay:
        taddr = out["target"]
        rproc, out["relay"] = spawn(
            "from app.bridge.relay import main; "
            f"main(['--target', '{taddr[0]}:{taddr[1]}', '--loss', '{a.loss}', "
            f"'--delay', '{a.delay}', '--lifetime', '{life}', '--idle', '{life}'"
            + (f", '--realtime-priority', '{other}'])" if other else "])")
        )
        procs.append(rproc)
    if a.bouncer:
        bproc, out["bouncer"] = spawn(
            "from app.target import serve_target; "
            f"serve_target('lumped', '127.0.0.1', 0, duration={life}, "
            f"realtime_priority={other})"
        )
        procs.append(bproc)
    return out


def _args(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bridge_response", description=__doc__)
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--plant", default="kinematic", help="target plant: kinematic, lumped")
    ap.add_argument("--loss", type=float, default=0.05)
    ap.add_argument("--delay", type=float, default=0.002)
    ap.add_argument("--no-relay", action="store_true", help="skip the faulty-link case")
    ap.add_argument(
        "--no-realtime",
        action="store_true",
        help="do not ask for SCHED_FIFO (asked by default, as the booth's station loop does)",
    )
    ap.add_argument(
        "--bouncer",
        action="store_true",
        help="also run the station's loop and bouncer on a lumped 1D target",
    )
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    return ap.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    a = _args(argv)
    prio = None if a.no_realtime else 50
    # target and relay stand for other machines: below the station's priority, so that
    # on this one machine they never hold off the station's response (they are not
    # what is measured, and on the booth they do not share its CPU)
    other = None if prio is None else prio - 10
    kids = _children(a, other)
    res: dict[str, Any] = {}
    try:
        rt, _ = request_fifo(prio, reset_on_fork=True)
        print(
            f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; SCHED_FIFO "
            f"{'on' if rt else 'off'} (station, target and relay processes); "
            f"virtual target ({a.plant}), {a.seconds:g} s a case"
        )
        floor = udp_floor(min(a.seconds, 5.0))
        res["floor"] = _figures(floor)
        s, resp, n = run_case(kids["target"], a.seconds)
        res["direct"] = _report("direct (loopback UDP)", s, resp, n, floor)
        if not a.no_relay:
            s, resp, n = run_case(kids["relay"], a.seconds)
            name = (
                f"through the relay: {a.loss * 100:g} % loss, {a.delay * 1e3:g} ms delay each way"
            )
            res["relay"] = _report(name, s, resp, n, floor)
        if a.bouncer:
            s, resp, n = run_bouncer(kids["bouncer"], a.seconds)
            name = "station loop + bouncer, lumped 1D target (plans only)"
            res["bouncer"] = _report(name, s, resp, n, floor)
    finally:
        for p in kids["procs"]:
            p.terminate()
            _, err = p.communicate(timeout=5)
            print(err.strip(), file=sys.stderr)
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
