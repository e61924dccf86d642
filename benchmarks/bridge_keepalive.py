"""The station's re-sender in real time: ``python -m benchmarks.bridge_keepalive``.

A station loop iteration that plans for 100 ms (a long plan on a loaded machine) must
not trip the target's 50 ms setpoint timeout: the bridge plant's re-sender thread sends
the plan window every 10 ms meanwhile. The virtual target (the kinematic platform)
serves from a process of its own; the station holds a height, sleeps ``--stall`` s in
its loop, ``--repeats`` times. Figures: the target's timeouts (floor 0) beside the
longest the station process went unscheduled (its re-sender's late wake-ups: above
40 ms the machine, not the bridge, starves the target). The test of the same case on
the simulated clock: tests/test_bridge_link.py. ``--json FILE`` writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from app.bridge.client import BridgePlant, connect
from app.plant import Fault, SetpointHorizon
from benchmarks._common import write_json
from benchmarks.bridge_response import spawn


def _hold(bp: BridgePlant, z: float, t_last: float) -> None:
    t0 = t_last + bp.spec.tick
    pose = np.zeros((2, 6))
    pose[:, 2] = z
    bp.command(SetpointHorizon(np.array([t0, t0 + 0.01]), pose))


def _run(bp: BridgePlant, seconds: float, z: float) -> list[Fault]:
    faults: list[Fault] = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        b = bp.read()
        faults += b.faults
        if len(b):
            _hold(bp, z, float(b.t[-1]))
    return faults


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m benchmarks.bridge_keepalive", description=__doc__)
    ap.add_argument("--stall", type=float, default=0.1)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    a = ap.parse_args(argv)
    proc, addr = spawn(
        "from app.target import serve_target; "
        "serve_target('kinematic', '127.0.0.1', 0, duration=300, realtime_priority=40)"
    )
    try:
        bp = connect(addr)
        try:
            _run(bp, 0.5, 0.02)
            bp.clear_response_times()
            timeouts = 0
            for _ in range(a.repeats):
                time.sleep(a.stall)  # one long loop iteration
                codes = {f.code for f in _run(bp, 0.2, 0.02)}
                if "bridge.setpoint_timeout" in codes:
                    timeouts += 1
                    bp.reset()
                    _run(bp, 0.2, 0.02)
            stall = bp.stats().stall_max
        finally:
            bp.close()
    finally:
        proc.terminate()
        proc.communicate(timeout=5)
    print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    print(
        f"loop stalls of {a.stall * 1e3:.0f} ms: {timeouts} of {a.repeats} tripped the target "
        f"(floor 0); station unscheduled for up to {stall * 1e3:.1f} ms "
        f"({'the machine kept up' if stall <= 0.04 else 'the machine did not keep up'})"
    )
    if a.json:
        figures = {"load_average": os.getloadavg()[0], "cpus": os.cpu_count()}
        figures |= {"stall_s": a.stall, "repeats": a.repeats, "timeouts": timeouts}
        figures |= {"timeouts_floor": 0, "unscheduled_max_ms": stall * 1e3}
        write_json(a.json, figures)
    return 0 if timeouts == 0 else 1


if __name__ == "__main__":
    raise SystemExit(main())
