"""Benchmark of the bridge: from a sample's arrival to its setpoint's departure.

``python -m app.bridge.bench [--seconds 10] [--plant kinematic]`` starts a virtual
target in its own process (the real target is another machine), optionally a fault
relay in a third (5 % loss, 2 ms delay each way), and runs a station loop against it:
every batch read, a 50 ms setpoint horizon computed (a 1 Hz, 10 mm heave with its
twist, like a planned trajectory) and commanded. The response time is measured from
the kernel's receive timestamp of the datagram (SO_TIMESTAMPNS) to the return of the
setpoint's ``sendto``. Target: p99 <= 1 ms (issue 6).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time

import numpy as np

from app.bridge.client import BridgeStats, connect
from app.plant import SetpointHorizon
from app.realtime import request_fifo


def _spawn(code: str) -> tuple[subprocess.Popen[str], tuple[str, int]]:
    """A child Python running ``code`` that prints ``udp://HOST:PORT`` on stderr."""
    p = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, bufsize=1)
    assert p.stderr is not None
    line = p.stderr.readline()
    m = re.search(r"udp://([\d.]+):(\d+)", line)
    if not m:
        p.kill()
        raise RuntimeError(f"child did not report its address: {line!r}")
    return p, (m.group(1), int(m.group(2)))


def run_case(
    target: tuple[str, int], seconds: float, warmup: float = 1.0
) -> tuple[BridgeStats, np.ndarray, int]:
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


def run_bouncer(target: tuple[str, int], seconds: float) -> tuple[BridgeStats, np.ndarray, int]:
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


def _report(name: str, s: BridgeStats, resp: np.ndarray, n: int) -> None:
    ms = 1e3
    pct = np.percentile(resp, [50, 90, 99, 99.9]) * ms if len(resp) else [np.nan] * 4
    print(f"\n{name}")
    print(
        f"  arrival -> setpoint departure: n={len(resp)}  p50 {pct[0]:.3f} ms  "
        f"p90 {pct[1]:.3f} ms  p99 {pct[2]:.3f} ms  p99.9 {pct[3]:.3f} ms  "
        f"max {resp.max() * ms if len(resp) else np.nan:.3f} ms  "
        f"(target p99 <= 1 ms: {'met' if len(resp) and pct[2] <= 1.0 else 'NOT met'})"
    )
    lat = "n/a" if s.latency is None else f"{s.latency * ms:.3f} ms"
    print(
        f"  samples {s.samples_in}, batches lost {s.batches_lost} ({s.loss * 100:.2f} %), "
        f"reordered {s.reordered}, duplicates {s.duplicates}, garbage {s.garbage}, "
        f"watchdog trips {s.watchdog_trips}"
    )
    print(
        f"  latency (one way, last) {lat}, jitter {s.jitter * ms:.3f} ms, "
        f"target status {'|'.join(s.target_state)}, loop iterations {n}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m app.bridge.bench", description=__doc__)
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
    a = ap.parse_args(argv)
    prio = None if a.no_realtime else 50
    # target and relay stand for other machines: below the station's priority, so that
    # on this one machine they never hold off the station's response (they are not
    # what is measured, and on the booth they do not share its CPU)
    other = None if prio is None else prio - 10
    life = 3 * a.seconds + 30
    procs: list[subprocess.Popen[str]] = []
    try:
        # every child first, so that none inherits this process's SCHED_FIFO at start-up
        tproc, taddr = _spawn(
            "from app.bridge.target import serve_target; "
            f"serve_target({a.plant!r}, '127.0.0.1', 0, duration={life}, "
            f"realtime_priority={other})"
        )
        procs.append(tproc)
        if not a.no_relay:
            rproc, raddr = _spawn(
                "from app.bridge.relay import main; "
                f"main(['--target', '{taddr[0]}:{taddr[1]}', '--loss', '{a.loss}', "
                f"'--delay', '{a.delay}', '--lifetime', '{life}', '--idle', '{life}'"
                + (f", '--realtime-priority', '{other}'])" if other else "])")
            )
            procs.append(rproc)
        if a.bouncer:
            bproc, baddr = _spawn(
                "from app.bridge.target import serve_target; "
                f"serve_target('lumped', '127.0.0.1', 0, duration={life}, "
                f"realtime_priority={other})"
            )
            procs.append(bproc)
        rt, _ = request_fifo(prio, reset_on_fork=True)
        print(
            f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; SCHED_FIFO "
            f"{'on' if rt else 'off'} (station, target and relay processes); "
            f"virtual target ({a.plant}), {a.seconds:g} s a case"
        )
        s, resp, n = run_case(taddr, a.seconds)
        _report("direct (loopback UDP)", s, resp, n)
        if not a.no_relay:
            s, resp, n = run_case(raddr, a.seconds)
            _report(
                f"through the relay: {a.loss * 100:g} % loss, {a.delay * 1e3:g} ms delay each way",
                s,
                resp,
                n,
            )
        if a.bouncer:
            s, resp, n = run_bouncer(baddr, a.seconds)
            _report("station loop + bouncer, lumped 1D target (plans only)", s, resp, n)
    finally:
        for p in procs:
            p.terminate()
            _, err = p.communicate(timeout=5)
            print(err.strip(), file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
