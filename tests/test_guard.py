"""The setpoint guard: whatever is asked, what leaves the station is within the limits.

The property tests chain adversarial horizons (jumps far outside the stroke, single-axis
excursions followed by sideways moves, tilt steps, NaN and inf, gaps in time, horizons
that start in the past or overlap the previous one) and check every sample that leaves,
and the seam to the previous horizon, against the limits. Their tolerance: 1e-6 of each
limit, plus 1e-9 absolute (m, rad, m/s; an axis whose stroke is zero).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.plant import PlatformLimits, SetpointHorizon
from app.station.guard import SINGLE_AXIS_OTHERS, GuardState, SetpointGuard, state_before
from app.tflex.description import limits as tflex_limits

TICK = 1e-3
REL, ABS = 1e-6, 1e-9
TFLEX = tflex_limits()
LUMPED_1D = PlatformLimits(stroke=(0.0, 0.0, 0.1), tilt=0.0, velocity=2.0, acceleration=30.0)
LUMPED_2D = PlatformLimits(
    stroke=(0.1, 0.0, 0.1), tilt=math.radians(11.5), velocity=2.0, acceleration=39.0
)
ALL_LIMITS = [TFLEX, LUMPED_1D, LUMPED_2D]


def _slack(limit: float) -> float:
    return limit * (1 + REL) + ABS


def _in_stroke_set(p: np.ndarray, lim: PlatformLimits) -> np.ndarray:
    """Per row of translations (n, 3): inside the box, or one axis out to stroke_single
    with the others within a tenth of their stroke."""
    box = np.array([_slack(s) for s in lim.stroke])
    ok = (np.abs(p) <= box).all(axis=1)
    if lim.stroke_single is not None:
        for axis in range(3):
            b = np.array([_slack(SINGLE_AXIS_OTHERS * s) for s in lim.stroke])
            b[axis] = _slack(lim.stroke_single)
            ok |= (np.abs(p) <= b).all(axis=1)
    return ok


def check_output(lim: PlatformLimits, out: SetpointHorizon, start: GuardState) -> None:
    """Every sample of ``out``, continuing from ``start``, within every limit."""
    if len(out) == 0:
        return
    assert np.isfinite(out.t).all() and np.isfinite(out.pose).all()
    assert np.isfinite(out.twist).all()
    assert out.t[0] > start.t, "a setpoint at or before the last one that left"
    assert _in_stroke_set(out.pose[:, :3], lim).all(), "outside the stroke set"
    assert (np.linalg.norm(out.pose[:, 3:], axis=1) <= _slack(lim.tilt)).all(), "tilt"
    h = np.diff(out.t, prepend=start.t)
    v = np.diff(out.pose, axis=0, prepend=start.pose[None, :]) / h[:, None]
    a = np.diff(v, axis=0, prepend=start.velocity[None, :]) / h[:, None]
    assert (np.abs(v[:, :3]) <= _slack(lim.velocity)).all(), "velocity"
    assert (np.abs(v[:, 3:]) <= _slack(lim.angular_velocity)).all(), "rotation rate"
    assert (np.abs(a[:, :3]) <= _slack(lim.acceleration)).all(), "acceleration"
    assert (np.abs(a[:, 3:]) <= _slack(lim.angular_acceleration)).all(), "rot. acceleration"
    # after the last setpoint the plant holds it: that stop is within the limits too
    a_hold = np.abs(v[-1]) / TICK
    assert (a_hold[:3] <= _slack(lim.acceleration)).all(), "ends moving"
    assert (a_hold[3:] <= _slack(lim.angular_acceleration)).all(), "ends turning"


# ----------------------------------------------------------------- the requests


@dataclass(frozen=True)
class Request:
    kind: str
    gap: float  # first time after the continuing state (negative: starts in the past)
    spacing: float
    pose: np.ndarray


def _times(start_t: float, r: Request) -> np.ndarray:
    return start_t + r.gap + r.spacing * np.arange(len(r.pose), dtype=np.float64)


@st.composite
def requests(draw: st.DrawFn) -> Request:
    kind = draw(st.sampled_from(["jump", "single", "sideways", "tilt", "smooth", "nonfinite"]))
    n = draw(st.integers(1, 40))
    gap = draw(st.sampled_from([TICK, TICK, TICK, 2 * TICK, 0.05, 1.0, 0.0, -0.01]))
    spacing = draw(st.sampled_from([TICK, TICK, 0.5 * TICK, 3 * TICK]))
    big = st.floats(-0.3, 0.3, allow_nan=False)
    pose = np.zeros((n, 6))
    if kind == "jump":
        pose[:] = draw(st.lists(big, min_size=6, max_size=6))
        if draw(st.booleans()):
            pose = np.array([draw(st.lists(big, min_size=6, max_size=6)) for _ in range(n)])
    elif kind in ("single", "sideways"):
        axis = draw(st.integers(0, 2))
        pose[:, axis] = draw(st.sampled_from([-1.0, 1.0])) * draw(st.floats(0.04, 0.15))
        if kind == "sideways":  # out at the end, then a sideways move
            other = (axis + draw(st.integers(1, 2))) % 3
            pose[n // 2 :, other] = draw(st.floats(-0.06, 0.06))
    elif kind == "tilt":
        pose[:, 3:] = draw(st.lists(st.floats(-0.4, 0.4), min_size=3, max_size=3))
    elif kind == "smooth":
        amp = np.array(draw(st.lists(st.floats(-0.06, 0.06), min_size=6, max_size=6)))
        w = draw(st.floats(1.0, 40.0))
        s = np.arange(n) * spacing
        pose = amp[None, :] * np.sin(w * s)[:, None]
    else:
        pose[:] = draw(st.lists(big, min_size=6, max_size=6))
        bad = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        pose[draw(st.integers(0, n - 1)), draw(st.integers(0, 5))] = bad
    return Request(kind, gap, spacing, pose)


def run_chain(lim: PlatformLimits, chain: list[Request], overlap: list[bool]) -> int:
    """Send the requests one after the other, each continuing where the previous one
    left off (after its end, or replacing it from its middle, as the station's loop
    does); check every output. Returns the number of horizons checked."""
    guard = SetpointGuard(lim, TICK)
    state = GuardState.at_rest()
    for req, cut in zip(chain, overlap, strict=True):
        t = _times(state.t, req)
        res = guard.apply(SetpointHorizon(t, req.pose), state)
        check_output(lim, res.horizon, state)
        if req.kind == "nonfinite":
            assert any(f.code == "guard.nonfinite" and f.severity == "error" for f in res.faults)
        if cut and len(res.horizon) > 2:  # the next one replaces this from its middle
            mid = float(res.horizon.t[len(res.horizon) // 2])
            state = state_before(res.horizon, mid, state)
        else:
            state = res.state
    return len(chain)


@settings(max_examples=1250, deadline=None)
@given(
    st.sampled_from(ALL_LIMITS),
    st.lists(st.tuples(requests(), st.booleans()), min_size=8, max_size=8),
)
def test_every_output_sample_is_within_the_limits(
    lim: PlatformLimits, chain: list[tuple[Request, bool]]
) -> None:
    """10,000 generated horizons in all: 1250 chains of 8."""
    run_chain(lim, [c[0] for c in chain], [c[1] for c in chain])


# ----------------------------------------------------------------- the cases found


def _ramp_z_with_x_held(lim: PlatformLimits) -> SetpointHorizon:
    """The case the review found: x held at 40 mm, z ramped towards 100 mm."""
    n = 400
    pose = np.zeros((n, 6))
    pose[:, 0] = 0.04
    pose[:, 2] = np.linspace(0.0, 0.1, n)
    return SetpointHorizon(TICK * np.arange(1, n + 1, dtype=np.float64), pose)


def test_z_ramp_beside_a_held_x_stops_within_the_acceleration_limit() -> None:
    start = GuardState(0.0, np.array([0.04, 0, 0, 0, 0, 0.0]), np.zeros(6))
    res = SetpointGuard(TFLEX, TICK).apply(_ramp_z_with_x_held(TFLEX), start)
    check_output(TFLEX, res.horizon, start)
    z = res.horizon.pose[:, 2]
    assert z.max() == pytest.approx(TFLEX.stroke[2], abs=1e-6)  # stops at the box's edge
    assert "limit.stroke" in {f.code for f in res.faults}


def test_single_axis_excursion_is_allowed_when_the_others_are_near_zero() -> None:
    pose = np.zeros((600, 6))
    s = np.linspace(0.0, 1.0, 600)
    pose[:, 2] = 0.09 * s * s * (3 - 2 * s)  # up to 90 mm and to rest: 0.23 m/s, 1.5 m/s^2
    h = SetpointHorizon(TICK * np.arange(1, 601, dtype=np.float64), pose)
    res = SetpointGuard(TFLEX, TICK).apply(h, GuardState.at_rest())
    assert res.faults == ()
    np.testing.assert_array_equal(res.horizon.pose, pose)


def test_sideways_move_waits_until_the_axis_is_back_in_the_box() -> None:
    guard = SetpointGuard(TFLEX, TICK)
    out_z = np.zeros(6)
    out_z[2] = 0.09
    state = GuardState.at_rest(0.0, out_z)
    pose = np.tile(out_z, (300, 1))
    pose[:, 0] = 0.04  # sideways while z is out at 90 mm
    res = guard.apply(SetpointHorizon(TICK * np.arange(1, 301, dtype=np.float64), pose), state)
    check_output(TFLEX, res.horizon, state)
    assert np.abs(res.horizon.pose[:, 0]).max() <= SINGLE_AXIS_OTHERS * 0.05 + 1e-9


def test_feasible_plan_passes_unchanged_without_faults() -> None:
    t = TICK * np.arange(1, 501, dtype=np.float64)
    pose = np.zeros((500, 6))
    pose[:, 2] = 0.03 * np.sin(np.pi * t / t[-1]) ** 2  # gentle: 0.19 m/s, 1.2 m/s^2
    res = SetpointGuard(LUMPED_1D, TICK).apply(SetpointHorizon(t, pose), GuardState.at_rest())
    assert res.faults == ()
    np.testing.assert_array_equal(res.horizon.pose, pose)
    h = np.diff(t, prepend=0.0)
    np.testing.assert_allclose(res.horizon.twist[:, 2], np.diff(pose[:, 2], prepend=0.0) / h)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_request_ramps_to_neutral_with_an_error(bad: float) -> None:
    guard = SetpointGuard(TFLEX, TICK)
    moving = GuardState(0.5, np.array([0.03, 0.0, 0.02, 0.05, 0.0, 0.0]), np.zeros(6))
    moving = GuardState(0.5, moving.pose, np.array([0.0, 0.0, 0.4, 0.0, 0.0, 0.0]))
    pose = np.zeros((20, 6))
    pose[7, 2] = bad
    req = SetpointHorizon(0.5 + TICK * np.arange(1, 21, dtype=np.float64), pose)
    res = guard.apply(req, moving)
    assert [f.severity for f in res.faults] == ["error"]
    assert res.faults[0].code == "guard.nonfinite"
    check_output(TFLEX, res.horizon, moving)
    np.testing.assert_allclose(res.horizon.pose[-1], 0.0, atol=1e-9)


def test_horizon_starting_in_the_past_leaves_only_its_future() -> None:
    start = GuardState.at_rest(1.0)
    pose = np.zeros((10, 6))
    pose[:, 2] = 1e-5
    t = 1.0 + TICK * np.arange(-4, 6, dtype=np.float64)  # 5 setpoints at or before 1.0 s
    res = SetpointGuard(LUMPED_1D, TICK).apply(SetpointHorizon(t, pose), start)
    assert len(res.horizon) == 5 and res.horizon.t[0] > 1.0
    assert "guard.past" in {f.code for f in res.faults}
    check_output(LUMPED_1D, res.horizon, start)


def test_a_horizon_that_ends_moving_gets_a_braking_tail() -> None:
    pose = np.zeros((50, 6))
    pose[:, 2] = 0.2 * TICK * np.arange(1, 51)  # 0.2 m/s, cut off at 10 mm
    h = SetpointHorizon(TICK * np.arange(1, 51, dtype=np.float64), pose)
    start = GuardState(0.0, np.zeros(6), np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0]))
    res = SetpointGuard(LUMPED_1D, TICK).apply(h, start)
    assert len(res.horizon) > 50
    np.testing.assert_array_equal(res.horizon.pose[:50], pose)
    check_output(LUMPED_1D, res.horizon, start)
    assert "limit.braking" in {f.code for f in res.faults}


def test_tilt_rate_is_limited_on_the_tflex() -> None:
    pose = np.zeros((200, 6))
    pose[:, 3] = math.radians(8)  # a tilt step: unbounded rotation rate asked
    h = SetpointHorizon(TICK * np.arange(1, 201, dtype=np.float64), pose)
    res = SetpointGuard(TFLEX, TICK).apply(h, GuardState.at_rest())
    codes = {f.code for f in res.faults}
    assert {"limit.angular_velocity", "limit.angular_acceleration"} & codes
    check_output(TFLEX, res.horizon, GuardState.at_rest())
    assert res.horizon.pose[-1, 3] == pytest.approx(math.radians(8), abs=1e-9)


def test_tflex_limits_name_their_rotation_limits() -> None:
    assert math.isfinite(TFLEX.angular_velocity) and math.isfinite(TFLEX.angular_acceleration)
    # rotation at the anchors' radius moves them as fast as a translation at the limit
    assert TFLEX.angular_velocity * 0.12 == pytest.approx(TFLEX.velocity)
    assert TFLEX.angular_acceleration * 0.12 == pytest.approx(TFLEX.acceleration)


def test_state_before_gives_the_rate_of_the_setpoint_before() -> None:
    t = np.array([1.0, 2.0, 3.0])
    pose = np.zeros((3, 6))
    pose[:, 2] = [0.1, 0.3, 0.6]
    start = GuardState.at_rest(0.0)
    h = SetpointHorizon(t, pose)
    s = state_before(h, 2.5, start)
    assert s.t == 2.0 and s.pose[2] == 0.3 and s.velocity[2] == pytest.approx(0.2)
    assert state_before(h, 0.5, start) is start
    assert state_before(h, 3.5, start).velocity[2] == 0.0  # held after the last
