"""The controller's estimators stay within physical bounds over hours: an estimate pushed
out of its plausibility limits restarts from the nominal value and re-converges (COR
filter, impulse-gain calibration, the force baseline's drift)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.bounce.ballistics import arrival, launch_speed_for_rise
from app.bounce.calibration import GAIN_PLAUSIBLE, BaselineDrift, OnlineCalibration
from app.bounce.estimator import COR_PLAUSIBLE, CORFilter
from app.bounce.events import Impact

M, G = 0.057, 9.81


def test_cor_pushed_out_of_bounds_restarts_from_nominal_and_reconverges() -> None:
    f = CORFilter(q=0.01, gate=4.0)
    s = CORFilter.initial(0.75)
    # a slide towards an implausible COR (a misread ball): within the gate each bounce
    for e in np.linspace(0.70, 0.40, 40):
        s, _ = f.update(s, float(e), 0.01**2)
        assert COR_PLAUSIBLE[0] <= s.e <= COR_PLAUSIBLE[1]
    assert s.recoveries >= 1
    # implausible bounces from the start: each would move it out, so it stays at nominal
    s = CORFilter.initial(0.75)
    for k in range(3):
        s, _ = f.update(s, 0.3, 0.003**2)
        assert s.e == 0.75 and s.recoveries == k + 1 and s.n == 0
    # and it converges on the real ball again
    for _ in range(30):
        s, _ = f.update(s, 0.72, 0.003**2)
    assert s.e == pytest.approx(0.72, abs=0.003)
    assert s.recoveries == 3


def test_cor_bounds_must_be_ordered() -> None:
    with pytest.raises(ValueError, match="bounds"):
        CORFilter(plausible=(0.9, 0.5))


def _impacts(
    gains: list[float], apex: float = 0.5, baseline_rate: float = 0.0, T: float = 0.009
) -> list[Impact]:
    """Contacts on a still platform at z = 0 after a drop from 1 m, flights to ``apex``
    (exact closed forms), each measured with its gain; the force baseline drifting."""
    out = []
    z = np.zeros(6)
    fl = arrival(1.0, 0.0, 0.0, G, math.inf)
    t, v_i = fl.tau, fl.v
    v_o = launch_speed_for_rise(apex, G, math.inf)
    for k in gains:
        J = k * (M * (v_o - v_i) + M * G * T)
        out.append(Impact(t, t + T, J, 0.0, 10.0, (0.0, 0.0), z, z, z, z, False, baseline_rate * t))
        fl = arrival(0.0, v_o, 0.0, G, math.inf)
        t += T + fl.tau
        v_i = fl.v
    return out


class Recorder:
    """The bouncer's side of the calibration: its nominal gain and the gains it is given."""

    class params:  # noqa: N801 (BounceParams's attribute)
        impulse_gain = 1.0

    def __init__(self) -> None:
        self.gains: list[float] = []

    def set_impulse_gain(self, g: float) -> None:
        self.gains.append(g)


def test_impulse_gain_out_of_band_recovers_to_nominal_then_reconverges() -> None:
    cal = OnlineCalibration()
    cal.arm(1.0)
    b = Recorder()
    low = 0.6 * GAIN_PLAUSIBLE[0]  # no sensor measures that low
    for ev in _impacts([low] * 8 + [0.69] * 12):
        cal.observe([ev], b)
        assert all(GAIN_PLAUSIBLE[0] <= g <= GAIN_PLAUSIBLE[1] for g in b.gains)
    assert cal.recoveries >= 1
    assert 1.0 in b.gains  # back to nominal
    assert cal.estimate is not None and cal.estimate.gain == pytest.approx(0.69, rel=5e-3)
    assert b.gains[-1] == pytest.approx(0.69, rel=5e-3)


def test_baseline_drifting_too_fast_empties_the_window() -> None:
    cal = OnlineCalibration()
    cal.arm(1.0)
    b = Recorder()
    for ev in _impacts([0.8] * 10, baseline_rate=0.1):  # a slow drift: trusted
        cal.observe([ev], b)
    assert cal.recoveries == 0 and b.gains[-1] == pytest.approx(0.8, rel=5e-3)
    assert cal.drift.rate() == pytest.approx(0.1, rel=1e-6)
    cal = OnlineCalibration()
    cal.arm(1.0)
    for ev in _impacts([0.8] * 10, baseline_rate=5.0):
        cal.observe([ev], b)
    assert cal.recoveries >= 1 and b.gains[-1] == 1.0


def test_drift_rate_forgets_a_restarted_clock() -> None:
    d = BaselineDrift(window=5)
    for t in range(5):
        d.add(float(t), 2.0 * t)
    assert d.rate() == pytest.approx(2.0)
    d.add(0.5, 100.0)  # the plant's clock restarted
    assert len(d.points) == 1 and d.rate() == 0.0
