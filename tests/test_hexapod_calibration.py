"""Online impulse-gain and drag calibration from flight times: against exact ballistic
flights with and without drag, and closed loop on the MuJoCo T-Flex with the thesis's
31 % low impulse."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.bounce.ballistics import arrival, launch_speed_for_rise
from app.bounce.calibration import (
    CalibrationParams,
    CalibrationState,
    Contact,
    ImpulseGainCalibrator,
    OnlineCalibration,
)

M, G = 0.057, 9.81


def contacts(gain: float, v_t: float, apexes: list[float], T: float = 0.009) -> list[Contact]:
    """A still platform at z = 0, flights to the given apexes (exact closed forms)."""
    out = []
    t = 0.0
    v_i = arrival(1.0, 0.0, 0.0, G, v_t).v  # dropped from 1 m
    t += arrival(1.0, 0.0, 0.0, G, v_t).tau
    for h in apexes:
        v_o = launch_speed_for_rise(h, G, v_t)
        J = gain * (M * (v_o - v_i) + M * G * T)
        out.append(Contact(t, t + T, J, 0.0, 0.0))
        fl = arrival(0.0, v_o, 0.0, G, v_t)
        t += T + fl.tau
        v_i = fl.v
    return out


def feed(cal: ImpulseGainCalibrator, cs: list[Contact], drop: float | None = 1.0):
    st = CalibrationState.initial(drop)
    est = None
    for c in cs:
        st, est = cal.update(st, c)
    return est


def test_gain_from_flight_times_without_drag() -> None:
    cal = ImpulseGainCalibrator(CalibrationParams(v_terminal_prior=22.0, identify_drag=False))
    est = feed(cal, contacts(0.69, math.inf, [0.5] * 8))
    assert est is not None
    # the prior (free air) against a drag-free truth: a bias well below 1 %
    assert est.gain == pytest.approx(0.69, rel=5e-3)


@pytest.mark.parametrize("v_t", [22.0, 9.0])
def test_gain_and_drag_from_flights_of_different_heights(v_t: float) -> None:
    rng = np.random.default_rng(4)
    apexes = list(rng.uniform(0.2, 1.0, 14))
    cal = ImpulseGainCalibrator()
    est = feed(cal, contacts(0.69, v_t, apexes))
    assert est is not None and est.bounces >= 12
    assert est.gain == pytest.approx(0.69, rel=3e-3)
    if v_t < 15:
        assert est.drag_identified
        assert est.v_terminal == pytest.approx(v_t, rel=0.1)


def test_first_bounce_uses_the_drop_height_and_merged_contacts_break_the_chain() -> None:
    cal = ImpulseGainCalibrator(CalibrationParams(min_bounces=1))
    cs = contacts(0.8, math.inf, [0.4, 0.4, 0.4])
    st = CalibrationState.initial(1.0)
    st, est = cal.update(st, cs[0])
    assert est is None
    st, est = cal.update(st, cs[1])
    assert est is not None and est.bounces == 1  # contact 0 from the drop and flight 0->1
    merged = Contact(cs[2].t_start, cs[2].t_end, cs[2].impulse * 2, 0.0, 0.0, merged=True)
    st, est = cal.update(st, merged)
    assert st.last is None and est is not None and est.bounces == 1


def test_too_few_bounces_give_no_estimate() -> None:
    cal = ImpulseGainCalibrator()
    assert feed(cal, contacts(0.69, math.inf, [0.5, 0.5])) is None


def test_closed_loop_on_the_t_flex_with_the_thesis_low_impulse() -> None:
    """hexapod-1d with impulse_gain 0.69: the estimate converges and is applied."""
    from app.station.loop import build_loop

    loop = build_loop("hexapod", {"ball": "tube", "impulse_gain": 0.69}, {}, lookahead=True)
    cal = OnlineCalibration()
    loop.set_reference(0.5)
    loop.arm(0.5)
    cal.arm(0.5)
    assert loop.plant.drop_ball(0.5)
    bounces = 0
    while loop.t < 8.0:
        tick = loop.step()
        cal.observe(tick.events, loop.bouncer)
        bounces += sum(type(e).__name__ == "Impact" for e in tick.events)
    assert bounces >= 10
    assert cal.estimate is not None
    assert cal.estimate.gain == pytest.approx(0.69, rel=0.03)
    assert loop.bouncer.forward.gain == pytest.approx(cal.estimate.gain, rel=0.02)
