"""1D bouncing through the bridge in real time: ``python -m benchmarks.bridge_closed_loop``.

The virtual target serves the thesis's lumped 1D plant from a process of its own (as the
real target is another machine), SCHED_FIFO where permitted; the station's own loop
(ControlLoop with the Bouncer) drives it over loopback UDP, then through the fault relay
in a third process (5 % loss, 2 ms delay each way, some reordering, duplicates and
garbage), and again after the target restarts mid-run. The tests run the same cases on
one simulated clock (tests/test_bridge_closed_loop.py), where they always assert; here
each figure is this machine's in real time, printed beside its floor, with what says
whether the machine kept real time (a virtual target that falls behind its 1 kHz is no
real-time target, and a lost ball then says nothing about the bridge).

``--seconds`` sets the first case's length (30 s); ``--no-relay`` skips the second.
Exit status 1 when a floor is not met. ``--json FILE`` writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from app.bounce.bouncer import BounceParams, Bouncer, Lost
from app.bridge.client import BridgePlant, BridgeStats, connect
from app.constants import G
from app.realtime import request_fifo
from app.station.loop import ControlLoop
from benchmarks._common import write_json
from benchmarks.bridge_response import spawn

CONTACT_N = 1.0  # N: a contact in the sampled force (the bouncer's own threshold)
CONTACT_S = 0.013  # s, a contact's length (3000 N/m, 3 Ns/m)


@dataclass
class Run:
    """What crossed the bridge in one run, and the bounces it shows."""

    t: np.ndarray
    force: np.ndarray
    lost: list[Lost]
    fault_codes: set[str]
    stats: BridgeStats
    wall: float = 0.0
    watchdog_trips: int = 0

    def impacts(self) -> np.ndarray:
        """Contact onsets: the force rises above CONTACT_N after >= 50 ms without."""
        idx = np.flatnonzero(self.force > CONTACT_N)
        if len(idx) == 0:
            return np.zeros(0)
        starts = idx[np.concatenate([[True], np.diff(self.t[idx]) > 0.05])]
        return self.t[starts]

    def apexes(self) -> np.ndarray:
        """Apex of each flight from its duration T (ball back at the same height):
        h = g T^2 / 8 (derived: free fall from the top for T / 2)."""
        flights = np.diff(self.impacts()) - CONTACT_S
        return np.asarray(G * flights**2 / 8.0)

    def real_time_problem(self) -> str | None:
        """Why this machine did not keep the target at its 1 kHz or the station fed."""
        progressed = float(self.t[-1] - self.t[0]) if len(self.t) else 0.0
        trips, stall = self.watchdog_trips, self.stats.stall_max
        if progressed < 0.95 * self.wall or trips or stall > 0.04:
            return (
                f"not real time here: {progressed:.2f} s of target time in {self.wall:.2f} s, "
                f"{trips} watchdog trips, station unscheduled for up to {stall * 1e3:.0f} ms, "
                f"load average {os.getloadavg()[0]:.1f}"
            )
        return None


def bounce_on(loop: ControlLoop, bp: BridgePlant, seconds: float, height: float = 0.5) -> Run:
    """Reset, arm, drop through the bridge, then run the loop for ``seconds``
    (of the plant's clock: real or simulated)."""
    loop.reset()
    loop.set_reference(height)
    loop.arm(height)
    if not loop.drop():
        raise RuntimeError("the target did not take the DROP_BALL (no simulation target?)")
    bp.clear_response_times()
    ts, fs, lost, codes = [], [], [], set()
    trips0 = bp.stats().watchdog_trips
    clock = bp._clock
    start = clock.now()
    while clock.now() < start + seconds:
        tick = loop.step()
        ts.append(tick.batch.t)
        fs.append(-tick.batch.tau[:, 2])
        lost += [e for e in tick.events if isinstance(e, Lost)]
        codes |= {f.code for f in tick.faults}
    st = bp.stats()
    t, f = np.concatenate(ts), np.concatenate(fs)
    return Run(t, f, lost, codes, st, clock.now() - start, st.watchdog_trips - trips0)


def sustained(run: Run, seconds: float, height: float = 0.5, allow_lost: bool = False) -> list[str]:
    """What keeps ``run`` from counting as bouncing sustained near ``height`` to the end:
    empty when it does. ``allow_lost``: a faulty link may hide part of a contact (a Lost
    event, then the ball picked up again); bouncing must still go on to the end."""
    out = []
    t_imp = run.impacts()
    period = 2.0 * np.sqrt(2.0 * height / G)  # flight time of a bounce to `height`
    if run.lost and not allow_lost:
        out.append(f"ball lost {len(run.lost)} times (floor 0)")
    if len(t_imp) < 0.7 * seconds / period:
        out.append(f"{len(t_imp)} impacts in {seconds:g} s (floor {0.7 * seconds / period:.0f})")
    elif run.t[-1] - t_imp[-1] >= 2.0 * period:
        out.append("the bouncing stopped before the end")
    late = run.apexes()[-10:]
    if not len(late) or abs(float(np.median(late)) - height) >= 0.3 * height:
        out.append(f"late apexes {np.round(late, 3)} m, reference {height} m (within 30 %)")
    bad = {"bridge.watchdog", "bridge.setpoint_timeout", "bridge.restart"} & run.fault_codes
    if bad:
        out.append(f"faults {sorted(bad)} (floor: none)")
    return out


def _bounce(addr: tuple[str, int], seconds: float) -> Run:
    bp = connect(addr)
    try:
        return bounce_on(_loop(bp), bp, seconds)
    finally:
        bp.close()


def _loop(bp: BridgePlant) -> ControlLoop:
    return ControlLoop(bp, Bouncer(BounceParams(), bp.spec.limits, bp.spec.tick))


def _spawn_target(port: int = 0) -> tuple[subprocess.Popen[str], tuple[str, int]]:
    """The virtual target in a process of its own, SCHED_FIFO where permitted (a real
    target's servo task is real-time; it uses a fifth of a core)."""
    return spawn(
        "from app.target import serve_target; "
        f"serve_target('lumped', '127.0.0.1', {port}, duration=300, realtime_priority=40)"
    )


def _end(proc: subprocess.Popen[str]) -> None:
    proc.terminate()
    try:
        proc.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


@contextlib.contextmanager
def _realtime_station() -> Iterator[bool]:
    """This process's loop at SCHED_FIFO where permitted, as at the booth."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    rt, _ = request_fifo(30, reset_on_fork=True)
    try:
        yield rt
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, before[0], before[1])


def _report(
    name: str, run: Run, problems: list[str], out: dict[str, object], extra: str = ""
) -> bool:
    """Print ``run``'s figures beside its floors, and put them in ``out[name]``."""
    s = run.stats
    apex = run.apexes()[-10:]
    print(f"\n{name}")
    print(
        f"  impacts {len(run.impacts())}, late apex median "
        f"{float(np.median(apex)) if len(apex) else float('nan'):.3f} m (reference 0.5 m), "
        f"lost {len(run.lost)}, faults {sorted(run.fault_codes) or 'none'}"
    )
    print(
        f"  link: samples {s.samples_in}, loss {s.loss * 100:.2f} %, missing "
        f"{s.samples_missing}, garbage {s.garbage}, duplicates {s.duplicates}{extra}"
    )
    why = run.real_time_problem()
    out[name] = {
        "impacts": len(run.impacts()),
        "late_apex_median_m": float(np.median(apex)) if len(apex) else None,
        "reference_m": 0.5,
        "lost": len(run.lost),
        "faults": sorted(run.fault_codes),
        "samples": s.samples_in,
        "loss": s.loss,
        "samples_missing": s.samples_missing,
        "garbage": s.garbage,
        "duplicates": s.duplicates,
        "real_time_problem": why,
        "not_met": problems,
        "floors_met": not problems,
    }
    print(f"  real time: {why or 'kept'}")
    for p in problems:
        print(f"  NOT met: {p}")
    if not problems:
        print("  floors met")
    return not problems


def _faulty_link_and_restart(seconds: float, out: dict[str, object]) -> bool:
    """The faulty link for ``seconds``, then a target restart under a running station."""
    target, (host, port) = _spawn_target()
    relay, addr = spawn(
        "from app.bridge.relay import main; "
        f"main(['--target', '{host}:{port}', '--loss', '0.05', '--delay', '0.002', "
        "'--reorder', '0.01', '--duplicate', '0.01', '--garbage', '0.01', "
        "'--seed', '3', '--lifetime', '300', '--realtime-priority', '40'])"
    )
    try:
        run = _bounce(addr, seconds)
        probs = sustained(run, seconds, allow_lost=True)
        if not 0.02 < run.stats.loss < 0.1:
            probs.append(f"loss {run.stats.loss * 100:.1f} % (2..10 %)")
        ok = _report(f"faulty link, {seconds:g} s", run, probs, out)
        bp = connect(addr)  # a station running when the target restarts
        try:
            loop = _loop(bp)
            seen: set[str] = set()
            for _ in range(200):
                seen |= {f.code for f in loop.step().faults}
            _end(target)  # the target restarts mid-run: same address, new boot
            box: list[subprocess.Popen[str]] = []
            spawner = threading.Thread(target=lambda: box.append(_spawn_target(port)[0]))
            spawner.start()  # the station's loop runs on meanwhile
            end = time.monotonic() + 20.0
            while (spawner.is_alive() or "bridge.restart" not in seen) and time.monotonic() < end:
                seen |= {f.code for f in loop.step().faults}
            spawner.join()
            target = box[0]
            probs = [] if "bridge.restart" in seen else ["the restart was not seen"]
            again = bounce_on(loop, bp, 6.0)
        finally:
            bp.close()
        probs += sustained(again, 6.0, allow_lost=True)
        return _report("after the target's restart, 6 s", again, probs, out) and ok
    finally:
        _end(relay)
        _end(target)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m benchmarks.bridge_closed_loop", description=__doc__
    )
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--no-relay", action="store_true")
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    a = ap.parse_args(argv)
    figures: dict[str, object] = {"load_average": os.getloadavg()[0], "cpus": os.cpu_count()}
    with _realtime_station() as rt:
        figures["station_fifo"] = rt
        print(
            f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs; "
            f"station SCHED_FIFO {'on' if rt else 'off'}"
        )
        target, addr = _spawn_target()
        try:
            run = _bounce(addr, a.seconds)
        finally:
            _end(target)
        probs = sustained(run, a.seconds)
        if run.stats.samples_in < 0.9 * a.seconds / 0.001:
            probs.append(f"{run.stats.samples_in} samples (floor {0.9 * a.seconds / 0.001:.0f})")
        figures["direct_samples_floor"] = 0.9 * a.seconds / 0.001
        ok = _report(f"direct (loopback UDP), {a.seconds:g} s", run, probs, figures)
        if not a.no_relay:
            ok = _faulty_link_and_restart(10.0, figures) and ok
    if a.json:
        write_json(a.json, figures)
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
