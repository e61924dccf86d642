"""The platform's tilt bias estimate (app.bounce.tilt_bias): it converges on landings that
a fixed hidden tilt moves, stays within its plausibility limit and starts again when
pinned there, leaves out implausible landings; the 2D loop on the ball's y velocity
settles; and a drawn world with joint offsets sustains in 2D (it lost the ball at ~6 s
without the estimate) with the landings near their targets."""

from __future__ import annotations

import numpy as np
import pytest

from app.bounce.tilt_bias import TiltBias, TiltBiasState
from app.headless.run import landing_errors, run_scenario, true_contacts
from app.headless.scenarios import load_scenario

DV, T = 6.0, 0.6  # the ball's vertical velocity change (m/s) and flight time (s)


def _bounces(tb: TiltBias, b_true: np.ndarray, n: int) -> list[TiltBiasState]:
    """Bounces in place: the ball lands ``Δv_n T δn_h`` from its prediction, ``δn_h`` the
    normal's error left by the estimate (``(b_y, -b_x)`` against the estimate's)."""
    st, out, t = TiltBiasState.initial(), [], 0.0
    for _ in range(n):
        st = tb.predict(st, t, np.zeros(2), DV)
        d = b_true - np.asarray(st.bias)
        landed = DV * T * np.array([d[1], -d[0]])
        t += T
        st = tb.update(st, t, landed)
        out.append(st)
    return out


def test_estimate_converges_to_the_hidden_tilt() -> None:
    b = np.array([0.5e-3, 5.2e-3])
    states = _bounces(TiltBias(0.2, 0.01, 0.02, 20), b, 40)
    assert states[-1].bias == pytest.approx(tuple(b), abs=1e-6)
    assert states[-1].updates == 40
    # an integrator: the error falls by (1 - gain) a bounce
    err = [float(np.linalg.norm(b - s.bias)) for s in states]
    assert err[9] == pytest.approx(0.8**10 * float(np.linalg.norm(b)), rel=1e-6)


def test_estimate_is_limited_and_starts_again_when_pinned() -> None:
    tb = TiltBias(0.5, 0.004, 0.05, 5)
    states = _bounces(tb, np.array([0.0, 0.009]), 12)
    assert max(abs(s.bias[1]) for s in states) <= 0.004 + 1e-12
    pinned = [s.pinned for s in states]
    assert 4 in pinned and states[pinned.index(4) + 1].bias == (0.0, 0.0)


def test_an_implausible_landing_is_left_out() -> None:
    tb = TiltBias(0.2, 0.01, 0.02, 20)
    st = tb.predict(TiltBiasState.initial(), 0.0, np.zeros(2), DV)
    st = tb.update(st, T, np.array([0.5, 0.0]))  # 0.5 m off: a knocked ball
    assert st.bias == (0.0, 0.0) and st.updates == 0 and st.prediction is None
    # no prediction (a new drop): nothing to compare with
    assert tb.update(st, 2 * T, np.zeros(2)).updates == 0


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="tilt bias"):
        TiltBias(1.5, 0.01, 0.02, 20)
    with pytest.raises(ValueError, match="tilt bias"):
        TiltBias(0.2, 0.01, 0.0, 20)


def test_2d_y_velocity_settles() -> None:
    """2D predicts the ball at its last y; the command is the estimate plus the damping
    of the last flight's y velocity. The ball's y velocity after contact k changes by
    ``-Δv_n (b_x - c_x)``, ``c`` the correction the command carried (planned one contact
    earlier); it settles to zero and the estimate to the hidden tilt."""
    tb = TiltBias(0.2, 0.01, 0.02, 20, planar=True, damping=0.5)
    b_x = 2e-3
    st = TiltBiasState.initial()
    y, v_y, c_next, t = 0.0, 0.0, 0.0, 0.0
    ys = []
    for _ in range(80):
        c_now = c_next  # the correction planned at the previous contact acts now
        st = tb.predict(st, t, np.array([0.0, y]), DV)
        v_y -= DV * (b_x - c_now)
        y += v_y * T
        t += T
        st = tb.update(st, t, np.array([0.0, y]))
        c_next = float(st.correction[0])
        ys.append(y)
    assert abs(v_y) < 1e-5
    assert st.bias[0] == pytest.approx(b_x, rel=1e-3)
    assert max(abs(v) for v in ys) < 0.1  # the ball stays on the plate


def test_a_drawn_world_with_joint_offsets_sustains_in_2d() -> None:
    """hexapod-2d-realistic, seed 0: its joint offsets tilt the platform 5.2 mrad about y
    and 0.5 mrad about x where the encoders see nothing; without the estimate the ball
    landed 25 mm off its prediction each bounce and was lost at ~6 s (landing error
    median 72 mm over 60 s)."""
    sc = load_scenario("hexapod-2d-realistic", {"plant.seed": 0, "run.duration": 15.0})
    res = run_scenario(sc)
    s = res.summary
    assert s["sustained"]
    # against the aimed point in x and y: 2D does not steer y back to 0, and the ball
    # keeps the ~17 mm it drifted in y while the estimate about x converged
    assert s["landing_error_median_mm"] < 25.0
    points, _ = landing_errors(res.record, true_contacts(res.record.force_true))
    assert np.all(np.abs(points[-5:, 1]) < 0.04)
    x_err = [abs(e.landed[0] - e.landing_pred[0]) for e in res.record.estimates[-10:]]
    assert float(np.median(x_err)) < 0.005  # the x landing where it was predicted
