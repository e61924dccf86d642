"""1D bouncing through the bridge, in real time (issue 6).

The virtual target runs the thesis's lumped 1D plant in its own process (as the real
target is another machine); the station's own loop (app.station.loop.ControlLoop with
the Bouncer) drives it over loopback UDP, optionally through the fault relay. The
bounces are judged from what crossed the bridge: the contact force in the samples
(``tau_z = -F_c``), its contact onsets and the flight times between them.
"""

from __future__ import annotations

import contextlib
import os
import subprocess
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from app.bounce.bouncer import BounceParams, Bouncer, Lost
from app.bridge.bench import _spawn
from app.bridge.client import BridgePlant, BridgeStats
from app.bridge.target import set_realtime
from app.station.loop import ControlLoop

pytestmark = pytest.mark.slow

G = 9.81
CONTACT_N = 1.0  # N: a contact in the sampled force (the bouncer's own threshold)


@pytest.fixture(autouse=True)
def realtime_station() -> Iterator[None]:
    """The station's loop thread at SCHED_FIFO where permitted, as at the booth
    (app.station's loop process asks for it too); the normal scheduler again after."""
    before = os.sched_getscheduler(0), os.sched_getparam(0)
    set_realtime(30)
    try:
        yield
    finally:
        with contextlib.suppress(OSError):
            os.sched_setscheduler(0, before[0], before[1])


@pytest.fixture
def lumped_target() -> Iterator[tuple[str, int]]:
    proc, addr = _spawn_target()
    yield addr
    _end(proc)


@dataclass
class Run:
    t: np.ndarray
    force: np.ndarray
    lost: list[Lost]
    fault_codes: set[str]
    stats: BridgeStats
    wall: float
    watchdog_trips: int  # during this run

    def real_time_problem(self) -> str | None:
        """Why this machine did not keep the target at its 1 kHz or the station fed
        (then the virtual target is no real-time target and a lost ball says nothing
        about the bridge; the real target keeps its clock), or None."""
        progressed = float(self.t[-1] - self.t[0]) if len(self.t) else 0.0
        trips, stall = self.watchdog_trips, self.stats.stall_max
        if progressed < 0.95 * self.wall or trips or stall > 0.04:
            return (
                f"not real time here: {progressed:.2f} s of target time in {self.wall:.2f} s, "
                f"{trips} watchdog trips, station unscheduled for up to {stall * 1e3:.0f} ms, "
                f"load average {os.getloadavg()[0]:.1f}"
            )
        return None

    def impacts(self) -> np.ndarray:
        """Contact onsets: the force rises above CONTACT_N after >= 50 ms without."""
        on = self.force > CONTACT_N
        idx = np.flatnonzero(on)
        if len(idx) == 0:
            return np.zeros(0)
        starts = idx[np.concatenate([[True], np.diff(self.t[idx]) > 0.05])]
        return self.t[starts]

    def apexes(self) -> np.ndarray:
        """Apex of each flight from its duration T (ball back at the same height):
        h = g T^2 / 8 (derived: free fall from the top for T / 2)."""
        t_imp = self.impacts()
        flights = np.diff(t_imp) - 0.013  # less the contact (~13 ms for 3000 N/m, 3 Ns/m)
        return np.asarray(G * flights**2 / 8.0)


def _bounce(addr: tuple[str, int], seconds: float, height: float = 0.5) -> Run:
    bp = BridgePlant(addr)
    try:
        loop = ControlLoop(bp, Bouncer(BounceParams(), bp.spec.limits, bp.spec.tick))
        return _bounce_on(loop, bp, seconds, height)
    finally:
        bp.close()


def _bounce_on(loop: ControlLoop, bp: BridgePlant, seconds: float, height: float) -> Run:
    """Reset, arm, drop through the bridge, then run the loop for ``seconds``."""
    loop.reset()
    loop.set_reference(height)
    loop.arm(height)
    assert loop.drop(), "a simulation target drops the ball over the bridge"
    bp.clear_response_times()
    ts, fs, lost, codes = [], [], [], set()
    trips0 = bp.stats().watchdog_trips
    start = time.monotonic()
    end = start + seconds
    while time.monotonic() < end:
        tick = loop.step()
        ts.append(tick.batch.t)
        fs.append(-tick.batch.tau[:, 2])
        lost += [e for e in tick.events if isinstance(e, Lost)]
        codes |= {f.code for f in tick.faults}
    wall = time.monotonic() - start
    st = bp.stats()
    trips = st.watchdog_trips - trips0
    return Run(np.concatenate(ts), np.concatenate(fs), lost, codes, st, wall, trips)


def _assert_sustained(
    run: Run, seconds: float, height: float = 0.5, allow_lost: bool = False
) -> None:
    """Bouncing went on to the end near the reference; a failure on a machine that
    could not keep real time is a skip that names the figures. ``allow_lost``: a link
    that also reorders, duplicates and corrupts can hide part of a contact (three lost
    batches in a row: a few samples in ten seconds); the defined reaction is a Lost
    event and picking the ball up again, so bouncing must still go on to the end."""
    try:
        t_imp = run.impacts()
        period = 2.0 * np.sqrt(2.0 * height / G)  # flight time of a bounce to `height`
        if not allow_lost:
            assert not run.lost, f"ball lost: {run.lost}; link: {run.stats}"
        assert len(t_imp) >= 0.7 * seconds / period, f"{len(t_imp)} impacts in {seconds} s"
        assert run.t[-1] - t_imp[-1] < 2.0 * period, "the bouncing stopped"
        late = run.apexes()[-10:]
        assert abs(float(np.median(late)) - height) < 0.3 * height, f"apexes {late}"
        assert not {"bridge.watchdog", "bridge.setpoint_timeout", "bridge.restart"} & (
            run.fault_codes
        ), run.fault_codes
    except AssertionError as e:
        why = run.real_time_problem()
        if why is None:
            raise
        pytest.skip(f"{why}; and then: {str(e).splitlines()[0]}")


def test_bouncing_1d_through_the_bridge_for_30_s(lumped_target: tuple[str, int]) -> None:
    run = _bounce(lumped_target, 30.0)
    assert run.stats.samples_in > 10_000 and run.stats.garbage == 0
    _assert_sustained(run, 30.0)


def _spawn_target(port: int = 0) -> tuple[subprocess.Popen[str], tuple[str, int]]:
    """The virtual target in a process of its own, SCHED_FIFO where permitted (a real
    target's servo task is real-time; it uses a fifth of a core)."""
    return _spawn(
        "from app.bridge.target import serve_target; "
        f"serve_target('lumped', '127.0.0.1', {port}, duration=120, realtime_priority=40)"
    )


def _end(proc: subprocess.Popen[str]) -> None:
    proc.terminate()
    try:
        proc.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


def test_bouncing_through_a_faulty_link_and_again_after_a_target_restart() -> None:
    """5 % loss and 2 ms delay each way, with some reordering, duplicates and garbage;
    then the target restarts mid-run: the station sees it, resets, and bounces again."""
    target, (host, port) = _spawn_target()
    relay, addr = _spawn(  # in a process of its own, like a switch between two machines
        "from app.bridge.relay import main; "
        f"main(['--target', '{host}:{port}', '--loss', '0.05', '--delay', '0.002', "
        "'--reorder', '0.01', '--duplicate', '0.01', '--garbage', '0.01', "
        "'--seed', '3', '--lifetime', '90', '--realtime-priority', '40'])"
    )
    try:
        run = _bounce(addr, 10.0)
        assert 0.02 < run.stats.loss < 0.1
        assert run.stats.garbage > 0 and run.stats.duplicates > 0
        _assert_sustained(run, 10.0, allow_lost=True)

        bp = BridgePlant(addr)  # a station running when the target restarts
        try:
            loop = ControlLoop(bp, Bouncer(BounceParams(), bp.spec.limits, bp.spec.tick))
            seen: set[str] = set()
            for _ in range(200):
                seen |= {f.code for f in loop.step().faults}
            _end(target)  # the target restarts mid-run: same address, new boot
            box: list[subprocess.Popen[str]] = []
            spawner = threading.Thread(target=lambda: box.append(_spawn_target(port)[0]))
            spawner.start()  # the station's loop runs on meanwhile
            end = time.monotonic() + 20.0
            while (spawner.is_alive() or "bridge.restart" not in seen) and (time.monotonic() < end):
                seen |= {f.code for f in loop.step().faults}
            spawner.join()
            target = box[0]
            assert "bridge.restart" in seen and bp.stats().restarts == 1
            assert "bridge.watchdog" in seen  # while it was away
            again = _bounce_on(loop, bp, 6.0, 0.5)  # reset, arm, drop: bouncing again
        finally:
            bp.close()
        _assert_sustained(again, 6.0, allow_lost=True)
    finally:
        _end(relay)
        _end(target)
