"""Stalls and the death of the station's loop process while it bounces over the bridge:
``python -m benchmarks.bridge_stalls [--stalls 10,30,50,200,2000] [--repeat N] [--json FILE]``.

The station's loop process (app.station.process.LoopProcess, plant ``bridge``) bounces
the ball in 1D against the virtual target (the thesis's lumped plant, in a process of
its own at SCHED_FIFO where permitted, as ``tflex target`` serves it). Each case stops
the loop process with SIGSTOP for the stall and lets it go on with SIGCONT (this
process at SCHED_FIFO meanwhile, so that the stall is the one asked), then counts the
bounces for ``--after`` s and reads the faults on both ends: the station's snapshot and
the target's own counts (its setpoint watchdog's trips, its status bits). A case that
ends in a fault is reset, armed and dropped again before the next, which also says
whether a reset recovers.

Floors (exit status 1 when one is not met): with no stall at all (``0``: the machine
alone, whose own stalls hit station and target alike) and with a stall shorter than the
60 ms of plan the target holds (10, 30, 50 ms), the bouncing goes on (more bounces
after it, no fault, no trip of the target's watchdog); a longer one (200 ms, 2 s) trips
the target's watchdog (it ramps to neutral), the station shows
``bridge.setpoint_timeout``, and a reset bounces again.

Then ``kill -9`` of the loop process while bouncing: how long the server takes to show
``fault`` / ``loop.ended`` (floor 100 ms), beside the same signal's delivery to a bare
child that holds a socket pair (what the operating system takes to end a process and
close its socket: the part no station can beat); whether the child was reaped; whether
the target ramped to neutral by its own watchdog; how long a reset then takes to
start the new loop process and whether it bounces.
"""

from __future__ import annotations

import argparse
import os
import select
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from app.bridge.protocol import Status
from app.realtime import request_fifo
from app.station.process import LoopProcess
from app.station.state import Action, OperatorSettings, Request, StationState
from benchmarks._common import write_json

SETTINGS = OperatorSettings("1d", 0.5, 0.5, 0.0)
PLAN_HELD_S = 0.06  # the window of plan each setpoint send carries (BridgeConfig.window)

_TARGET = """
import sys
from app.bridge.target import TargetConfig, VirtualTarget
from sim.lumped import LumpedParams, LumpedPlant1D
t = VirtualTarget(LumpedPlant1D(LumpedParams()), port=0, config=TargetConfig(realtime_priority=40))
print(f"udp://{t.address[0]}:{t.address[1]}", flush=True)
t.start()
for _ in sys.stdin:
    s = t.stats()
    print(s.timeouts, s.status, s.ticks, s.overruns, flush=True)
t.stop()
"""


class TargetProcess:
    """The virtual target in a process of its own, asked for its counts on stdin."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-c", _TARGET],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            text=True,
            bufsize=1,
        )
        assert self.proc.stdout is not None
        line = self.proc.stdout.readline().strip()
        if not line.startswith("udp://"):
            self.proc.kill()
            raise RuntimeError(f"the target did not report its address: {line!r}")
        host, port = line.removeprefix("udp://").rsplit(":", 1)
        self.address = f"{host}:{port}"

    def counts(self) -> tuple[int, Status, int, int]:
        """(setpoint watchdog trips, status bits, ticks, overruns) now."""
        assert self.proc.stdin is not None and self.proc.stdout is not None
        self.proc.stdin.write("?\n")
        self.proc.stdin.flush()
        a, b, c, d = (int(x) for x in self.proc.stdout.readline().split())
        return a, Status(b), c, d

    def close(self) -> None:
        if self.proc.stdin is not None:
            self.proc.stdin.close()
        try:
            self.proc.wait(5.0)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        if self.proc.stdout is not None:
            self.proc.stdout.close()


def station_on(target: TargetProcess) -> LoopProcess:
    """The station's loop process on the bridge to ``target``, started."""
    lp = LoopProcess(
        "bridge", initial=SETTINGS, loop_kwargs={"plant_params": {"target": target.address}}
    )
    lp.start()
    return lp


def wait_until(cond: Callable[[], bool], timeout: float, poll: float = 0.01) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(poll)
    return cond()


def bouncing(station: LoopProcess, bounces: int = 2, timeout: float = 20.0) -> bool:
    """The station bouncing with ``bounces`` counted (from a fault: reset, arm, drop)."""
    snap = station.snapshot()
    if snap.state is not StationState.BOUNCING:
        reset = snap.state is not StationState.IDLE
        if reset and not station.submit(Request(Action.RESET)).result(timeout=30).accepted:
            return False
        for action in (Action.ARM, Action.DROP):
            if not station.submit(Request(action)).result(timeout=10).accepted:
                return False
    return wait_until(lambda: station.snapshot().bounces >= bounces, timeout)


def stall(pid: int, seconds: float) -> float:
    """Stop the process ``pid`` for ``seconds`` (this thread at SCHED_FIFO meanwhile,
    where permitted, so that the stall is the one asked); the stall it was (s)."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    request_fifo(60)
    try:
        t0 = time.monotonic()
        os.kill(pid, signal.SIGSTOP)
        time.sleep(seconds)
        os.kill(pid, signal.SIGCONT)
        return time.monotonic() - t0
    finally:
        os.sched_setscheduler(0, before[0], before[1])


def _codes(station: LoopProcess) -> set[str]:
    return {f.code for f in station.snapshot().faults}


def error_codes(station: LoopProcess) -> list[str]:
    return sorted(f.code for f in station.snapshot().faults if f.severity in ("error", "estop"))


def stall_case(
    station: LoopProcess, target: TargetProcess, ms: int, after: float
) -> dict[str, Any]:
    """One stall while bouncing: the bounces before and after, the faults on both ends."""
    ready = bouncing(station)
    trips0 = target.counts()[0]
    before = station.snapshot().bounces
    took = stall(station.pid, ms / 1000) if ms > 0 else 0.0  # 0: the machine alone
    t_end = time.monotonic() + after
    while time.monotonic() < t_end and station.snapshot().state is StationState.BOUNCING:
        time.sleep(0.01)
    if station.snapshot().state is not StationState.BOUNCING:  # the target's news arrive
        wait_until(lambda: "bridge.setpoint_timeout" in error_codes(station), 2.0)
    trips, status, _, _ = target.counts()
    snap = station.snapshot()
    out: dict[str, Any] = {
        "stall_ms": ms,
        "stall_measured_ms": round(took * 1e3, 2),
        "bouncing_before": ready,
        "bounces_before": before,
        "bounces_after": snap.bounces,
        "state": str(snap.state),
        "station_faults": error_codes(station),
        "station_fault_messages": [
            f"{f.code}: {f.message}" for f in snap.faults if f.severity in ("error", "estop")
        ],
        "station_warnings": sorted(f.code for f in snap.faults if f.severity == "warning"),
        "target_watchdog_trips": trips - trips0,
        "target_ramped": bool(status & (Status.RAMPING | Status.AT_NEUTRAL)),
    }
    if snap.state is not StationState.BOUNCING:
        t0 = time.monotonic()
        out["reset_bounces_again"] = bouncing(station, 1)
        out["reset_to_bounce_s"] = round(time.monotonic() - t0, 2)
        after_reset = station.snapshot()
        out["after_reset"] = f"{after_reset.state}: {[f.code for f in after_reset.faults]}"
    return out


def stall_floor(case: dict[str, Any]) -> str | None:
    """What is wrong with a case, by the floors in the module's docstring."""
    if not case["bouncing_before"]:
        return "never bounced before the stall"
    if case["stall_ms"] / 1000 < PLAN_HELD_S:
        ok = (
            case["state"] == "bouncing"
            and case["bounces_after"] > case["bounces_before"]
            and not case["station_faults"]
            and case["target_watchdog_trips"] == 0
        )
        return None if ok else "the bouncing did not ride through"
    ok = (
        case["target_watchdog_trips"] == 1
        and "bridge.setpoint_timeout" in case["station_faults"]
        and case.get("reset_bounces_again", False)
    )
    return None if ok else "no trip of the target's watchdog, no fault shown, or no recovery"


def bare_kill_floor(n: int = 5) -> float:
    """SIGKILL of a bare child holding one end of a socket pair to this process seeing
    the socket end (s, median of ``n``): what the operating system takes."""
    out = []
    for _ in range(n):
        a, b = socket.socketpair()
        code = "import socket, sys, time; s = socket.socket(fileno=int(sys.argv[1])); "
        code += "s.sendall(b'x'); time.sleep(60)"
        p = subprocess.Popen([sys.executable, "-c", code, str(b.fileno())], pass_fds=(b.fileno(),))
        b.close()
        a.recv(1)
        t0 = time.monotonic()
        p.kill()
        select.select([a], [], [], 10.0)
        a.recv(1)
        out.append(time.monotonic() - t0)
        p.wait()
        a.close()
    return float(np.median(out))


def kill_case(station: LoopProcess, target: TargetProcess) -> dict[str, Any]:
    """``kill -9`` of the loop process while bouncing."""
    ready = bouncing(station)
    trips0 = target.counts()[0]
    dead = station.pid
    t0 = time.monotonic()
    os.kill(dead, signal.SIGKILL)
    # loop.ended, not a fault that the machine's own stalls caused just before
    shown = wait_until(lambda: "loop.ended" in _codes(station), 10.0, poll=0.0005)
    seen_s = time.monotonic() - t0
    ended_s = None if station.ended_at is None else station.ended_at - t0
    snap = station.snapshot()  # as it was shown, before the reset below
    codes = [f.code for f in snap.faults]
    refused = station.submit(Request(Action.STOP)).result(timeout=5)
    wait_until(lambda: bool(station.exit_codes), 5.0)
    try:
        os.waitpid(dead, os.WNOHANG)
        reaped = False
    except ChildProcessError:
        reaped = True
    ramped = wait_until(lambda: target.counts()[0] > trips0, 5.0, poll=0.05)
    status = target.counts()[1]
    t1 = time.monotonic()
    reset = station.submit(Request(Action.RESET)).result(timeout=120)
    reset_s = time.monotonic() - t1
    again = reset.accepted and bouncing(station, 1)
    return {
        "bouncing_before": ready,
        "fault_shown": shown and "loop.ended" in codes and snap.state is StationState.FAULT,
        "fault_seen_s": round(seen_s, 4),
        "ended_seen_s": None if ended_s is None else round(ended_s, 4),
        "actions_unavailable": (not refused.accepted) and refused.unavailable,
        "exit_codes": list(station.exit_codes),
        "reaped": reaped,
        "target_watchdog_tripped": ramped,
        "target_ramped": bool(status & (Status.RAMPING | Status.AT_NEUTRAL)),
        "reset_accepted": reset.accepted,
        "reset_s": round(reset_s, 2),
        "bounces_again": again,
    }


def summary(cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per stall: how many cases, how many bounced on, the faults by code, the target's
    watchdog trips, the resets that bounced again."""
    out = []
    for ms in sorted({c["stall_ms"] for c in cases}):
        cs = [c for c in cases if c["stall_ms"] == ms]
        faults: dict[str, int] = {}
        for c in cs:
            for code in c["station_faults"]:
                faults[code] = faults.get(code, 0) + 1
        measured = [c["stall_measured_ms"] for c in cs]
        out.append(
            {
                "stall_ms": ms,
                "cases": len(cs),
                "measured_ms_max": max(measured),
                "bounced_on": sum(c["state"] == "bouncing" for c in cs),
                "bounces_before": sum(c["bounces_before"] for c in cs),
                "bounces_after": sum(c["bounces_after"] for c in cs),
                "station_faults": faults,
                "target_watchdog_trips": sum(c["target_watchdog_trips"] for c in cs),
                "resets_bounced_again": sum(bool(c.get("reset_bounces_again")) for c in cs),
            }
        )
    return out


def _summary_table(rows: list[dict[str, Any]]) -> None:
    print(
        f"{'stall ms':>9} {'cases':>5} {'max meas.':>9} {'bounced on':>10} "
        f"{'target trips':>12} {'resets ok':>9}  station faults"
    )
    for r in rows:
        faults = ", ".join(f"{k} x{v}" for k, v in r["station_faults"].items()) or "-"
        print(
            f"{r['stall_ms']:>9} {r['cases']:>5} {r['measured_ms_max']:>9} "
            f"{r['bounced_on']:>10} {r['target_watchdog_trips']:>12} "
            f"{r['resets_bounced_again']:>9}  {faults}"
        )


def _table(cases: list[dict[str, Any]]) -> None:
    print(f"{'stall ms':>9} {'measured':>9} {'before':>7} {'after':>6}  state     faults")
    for c in cases:
        faults = ", ".join(c["station_faults"]) or "-"
        extra = f"  target trips {c['target_watchdog_trips']}"
        if "reset_bounces_again" in c:
            extra += f", reset bounces again: {c['reset_bounces_again']}"
        print(
            f"{c['stall_ms']:>9} {c['stall_measured_ms']:>9} {c['bounces_before']:>7} "
            f"{c['bounces_after']:>6}  {c['state']:<9} {faults}{extra}"
        )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--stalls", default="0,10,30,50,200,2000", help="ms, comma-separated (0: no stall)"
    )
    ap.add_argument("--repeat", type=int, default=3, help="times each stall is injected")
    ap.add_argument("--after", type=float, default=3.0, help="s of bouncing watched after")
    ap.add_argument("--no-kill", action="store_true", help="skip the kill -9 case")
    ap.add_argument("--json", help="write the figures to this file")
    a = ap.parse_args(argv)
    try:
        stalls = [int(x) for x in a.stalls.split(",") if x.strip()]
    except ValueError:
        ap.error(f"--stalls {a.stalls!r}: expected ms, comma-separated, e.g. 10,30,50")
    if not stalls or min(stalls) < 0 or a.repeat < 1 or a.after <= 0:
        ap.error("--stalls must be ms >= 0, --repeat >= 1, --after > 0")
    target = TargetProcess()
    problems: list[str] = []
    figures: dict[str, Any] = {}
    try:
        station = station_on(target)
        try:
            cases = []
            for ms in stalls:
                for _ in range(a.repeat):
                    cases.append(stall_case(station, target, ms, a.after))
                    print(f"stall {ms} ms: {cases[-1]}", flush=True)
            _table(cases)
            figures["summary"] = summary(cases)
            _summary_table(figures["summary"])
            problems += [f"stall {c['stall_ms']} ms: {p}" for c in cases if (p := stall_floor(c))]
            figures["stalls"] = cases
            if not a.no_kill:
                floor = bare_kill_floor()
                k = kill_case(station, target)
                k["bare_kill_floor_s"] = round(floor, 4)
                figures["kill"] = k
                print(
                    f"kill -9: fault shown after {k['fault_seen_s'] * 1e3:.1f} ms (floor 100 ms; "
                    f"a bare child's socket end seen after {floor * 1e3:.1f} ms); {k}"
                )
                if not (k["fault_shown"] and k["fault_seen_s"] <= 0.1):
                    problems.append("kill -9: fault not shown within 100 ms")
                if not (k["reaped"] and k["actions_unavailable"] and k["target_watchdog_tripped"]):
                    problems.append(
                        "kill -9: not reaped, actions not refused, or target not ramped"
                    )
                if not k["bounces_again"]:
                    problems.append("kill -9: a reset did not bounce again")
        finally:
            station.close()
    finally:
        target.close()
    figures["problems"] = problems
    if a.json:
        write_json(a.json, figures)
    for p in problems:
        print(f"FLOOR NOT MET: {p}")
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
