"""1D bouncing through the bridge, in real time (issue 6).

The virtual target runs the thesis's lumped 1D plant in its own process (as the real
target is another machine); the station's own loop (app.station.loop.ControlLoop with
the Bouncer) drives it over loopback UDP, optionally through the fault relay. The
bounces are judged from what crossed the bridge: the contact force in the samples
(``tau_z = -F_c``), its contact onsets and the flight times between them.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
import pytest

from app.bounce.bouncer import BounceParams, Bouncer, Lost
from app.bridge.bench import _spawn
from app.bridge.client import BridgePlant, BridgeStats
from app.station.loop import ControlLoop

pytestmark = pytest.mark.slow

G = 9.81
CONTACT_N = 1.0  # N: a contact in the sampled force (the bouncer's own threshold)


@pytest.fixture(scope="module")
def lumped_target() -> Iterator[tuple[str, int]]:
    proc, addr = _spawn(
        "from app.bridge.target import serve_target; "
        "serve_target('lumped', '127.0.0.1', 0, duration=300)"
    )
    yield addr
    proc.terminate()
    try:
        proc.communicate(timeout=5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.communicate()


@dataclass
class Run:
    t: np.ndarray
    force: np.ndarray
    lost: list[Lost]
    fault_codes: set[str]
    stats: BridgeStats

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
        bouncer = Bouncer(BounceParams(), bp.spec.limits, bp.spec.tick)
        loop = ControlLoop(bp, bouncer)
        loop.reset()
        loop.set_reference(height)
        loop.arm(height)
        assert loop.drop(), "a simulation target drops the ball over the bridge"
        ts, fs, lost, codes = [], [], [], set()
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            tick = loop.step()
            ts.append(tick.batch.t)
            fs.append(-tick.batch.tau[:, 2])
            lost += [e for e in tick.events if isinstance(e, Lost)]
            codes |= {f.code for f in tick.faults}
        return Run(np.concatenate(ts), np.concatenate(fs), lost, codes, bp.stats())
    finally:
        bp.close()


def _assert_sustained(run: Run, seconds: float, height: float = 0.5) -> None:
    t_imp = run.impacts()
    period = 2.0 * np.sqrt(2.0 * height / G)  # flight time of a bounce to `height`
    assert not run.lost, f"ball lost: {run.lost}"
    assert len(t_imp) >= 0.7 * seconds / period, f"{len(t_imp)} impacts in {seconds} s"
    assert run.t[-1] - t_imp[-1] < 2.0 * period, "the bouncing stopped"
    late = run.apexes()[-10:]
    assert abs(float(np.median(late)) - height) < 0.3 * height, f"apexes {late}"
    assert not {"bridge.watchdog", "bridge.setpoint_timeout", "bridge.restart"} & (
        run.fault_codes
    ), run.fault_codes


def test_bouncing_1d_through_the_bridge_for_30_s(lumped_target: tuple[str, int]) -> None:
    run = _bounce(lumped_target, 30.0)
    assert run.stats.samples_in > 0.9 * 30_000  # the target's 1 kHz, in real time
    _assert_sustained(run, 30.0)


def test_bouncing_through_5_percent_loss_and_2_ms_delay(
    lumped_target: tuple[str, int],
) -> None:
    host, port = lumped_target
    relay, addr = _spawn(  # in a process of its own, like a switch between two machines
        "from app.bridge.relay import main; "
        f"main(['--target', '{host}:{port}', '--loss', '0.05', '--delay', '0.002', "
        "'--seed', '3', '--lifetime', '60'])"
    )
    try:
        run = _bounce(addr, 10.0)
    finally:
        relay.terminate()
        relay.communicate(timeout=5)
    assert 0.02 < run.stats.loss < 0.1
    _assert_sustained(run, 10.0)
