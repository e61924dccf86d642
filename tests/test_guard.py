"""The setpoint guard: whatever is asked, what leaves the station is within the limits."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from app.plant import PlatformLimits, SetpointHorizon
from app.station.guard import GuardState, SetpointGuard

TICK = 1e-3
TFLEX_LIKE = PlatformLimits(
    stroke=(0.05, 0.05, 0.05),
    tilt=np.radians(10),
    velocity=1.0,
    acceleration=50.0,
    stroke_single=0.1,
)
LUMPED = PlatformLimits(stroke=(0.0, 0.0, 0.1), tilt=0.0, velocity=2.0, acceleration=30.0)


def _horizon(pose: np.ndarray, t0: float = TICK) -> SetpointHorizon:
    return SetpointHorizon(t0 + TICK * np.arange(len(pose), dtype=np.float64), pose)


def _check(limits: PlatformLimits, out: SetpointHorizon, start: GuardState) -> None:
    p = np.vstack([start.pose[:3], out.pose[:, :3]])
    box = np.asarray(limits.stroke)
    far = np.abs(out.pose[:, :3]) > box + 1e-9
    assert np.all(far.sum(axis=1) <= 1)
    assert np.all(np.abs(out.pose[:, :3]) <= (limits.stroke_single or 0.0) + box + 1e-9)
    if limits.stroke_single is None:
        assert not far.any()
    assert np.all(np.linalg.norm(out.pose[:, 3:], axis=1) <= limits.tilt + 1e-9)
    v = np.diff(p, axis=0) / TICK
    assert np.all(np.abs(v) <= limits.velocity + 1e-6)
    a = np.diff(np.vstack([start.velocity, v]), axis=0) / TICK
    assert np.all(np.abs(a) <= limits.acceleration * (1 + 1e-6) + 1e-6)


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, (40, 6), elements=st.floats(-0.3, 0.3)),
    st.sampled_from([TFLEX_LIKE, LUMPED]),
)
def test_any_request_leaves_within_limits(pose: np.ndarray, limits: PlatformLimits) -> None:
    guard = SetpointGuard(limits, TICK)
    start = GuardState.at_rest()
    res = guard.apply(_horizon(pose), start)
    _check(limits, res.horizon, start)


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, (30, 6), elements=st.floats(-0.3, 0.3)),
    st.sampled_from([TFLEX_LIKE, LUMPED]),
    st.sampled_from([1.0, 1e-5]),
    st.booleans(),
)
def test_twist_is_the_rate_of_what_leaves(
    pose: np.ndarray, limits: PlatformLimits, scale: float, with_twist: bool
) -> None:
    """Limited or not, the translational twist that leaves is the finite difference of
    the poses that leave (from the last setpoint), the rotational one as requested."""
    pose = pose * scale
    n = len(pose)
    asked = pose[::-1].copy() if with_twist else np.zeros((0, 6))
    start = GuardState(0.0, np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0]), np.array([0, 0, 0.05]))
    t = TICK * np.arange(1, n + 1, dtype=np.float64)
    res = SetpointGuard(limits, TICK).apply(SetpointHorizon(t, pose, asked), start)
    out = res.horizon
    np.testing.assert_array_equal(out.t, t)
    p = np.vstack([start.pose[:3], out.pose[:, :3]])
    h = np.diff(np.concatenate(([start.t], t)))
    np.testing.assert_allclose(out.twist[:, :3], np.diff(p, axis=0) / h[:, None], rtol=1e-12)
    np.testing.assert_array_equal(out.twist[:, 3:], asked[:, 3:] if with_twist else 0.0)
    np.testing.assert_array_equal(res.state.pose, out.pose[-1])
    if not res.faults:
        np.testing.assert_array_equal(out.pose, pose)
        np.testing.assert_array_equal(res.state.velocity, out.twist[-1, :3])


def test_feasible_plan_passes_unchanged_without_faults() -> None:
    t = TICK * np.arange(1, 501, dtype=np.float64)
    pose = np.zeros((500, 6))
    pose[:, 2] = 0.03 * np.sin(np.pi * t / t[-1]) ** 2  # gentle: 0.19 m/s, 1.2 m/s^2
    guard = SetpointGuard(LUMPED, TICK)
    res = guard.apply(SetpointHorizon(t, pose), GuardState.at_rest())
    assert res.faults == ()
    np.testing.assert_allclose(res.horizon.pose, pose)


def test_stroke_violation_is_clipped_and_reported() -> None:
    pose = np.zeros((300, 6))
    pose[:, 2] = np.linspace(0.0, 0.2, 300)  # asks for 0.2 m on a 0.1 m stroke
    res = SetpointGuard(LUMPED, TICK).apply(_horizon(pose), GuardState.at_rest())
    codes = {f.code for f in res.faults}
    assert "limit.stroke" in codes
    assert res.horizon.pose[:, 2].max() <= 0.1 + 1e-12
    assert "100" in next(f.message for f in res.faults if f.code == "limit.stroke")


def test_step_request_is_rate_limited_and_continues_from_last_state() -> None:
    pose = np.zeros((200, 6))
    pose[:, 2] = 0.05  # a step: infinite velocity asked
    guard = SetpointGuard(LUMPED, TICK)
    start = GuardState.at_rest()
    res = guard.apply(_horizon(pose), start)
    assert {"limit.velocity", "limit.acceleration"} & {f.code for f in res.faults}
    _check(LUMPED, res.horizon, start)
    assert res.horizon.pose[-1, 2] == np.float64(res.state.pose[2])


def test_tilt_limited() -> None:
    pose = np.zeros((50, 6))
    pose[:, 3] = np.radians(30)
    lim = PlatformLimits((0.05,) * 3, np.radians(10), 1e3, 1e6)
    res = SetpointGuard(lim, TICK).apply(_horizon(pose), GuardState.at_rest())
    assert "limit.tilt" in {f.code for f in res.faults}
    assert np.degrees(np.linalg.norm(res.horizon.pose[:, 3:], axis=1)).max() <= 10 + 1e-9


def test_ramp_to_neutral_ends_at_rest_within_limits() -> None:
    guard = SetpointGuard(TFLEX_LIKE, TICK)
    start = GuardState(1.0, np.array([0.04, -0.02, 0.03, 0.05, 0.0, 0.0]), np.zeros(3))
    ramp = guard.ramp_to_neutral(start)
    np.testing.assert_allclose(ramp.pose[-1], 0.0, atol=1e-12)
    assert ramp.t[0] > start.t
    res = guard.apply(ramp, start)
    assert res.faults == ()


def test_stroke_check_to_the_slack_on_either_side() -> None:
    guard = SetpointGuard(TFLEX_LIKE, TICK)
    for sign in (1.0, -1.0):
        pose = np.zeros((3, 6))
        pose[:, 1] = sign * (0.05 + 0.5e-9)  # within the slack: left as asked
        start = GuardState(0.0, pose[0].copy(), np.zeros(3))
        res = guard.apply(SetpointHorizon(TICK * np.arange(1.0, 4.0), pose), start)
        assert "limit.stroke" not in {f.code for f in res.faults}
        np.testing.assert_array_equal(res.horizon.pose[:, :3], pose[:, :3])
        pose[:, 1] = sign * 0.0501  # beyond: clipped to the stroke
        pose[:, 0] = 0.03  # (not a single-axis excursion)
        start = GuardState(0.0, pose[0].copy(), np.zeros(3))
        res = guard.apply(SetpointHorizon(TICK * np.arange(1.0, 4.0), pose), start)
        assert "limit.stroke" in {f.code for f in res.faults}
        assert np.abs(res.horizon.pose[:, 1]).max() <= 0.05


def test_a_horizon_starting_in_the_past_is_spaced_by_at_least_a_tick() -> None:
    pose = np.zeros((4, 6))
    pose[:, 2] = 1e-5 * np.arange(1, 5)
    t = np.array([0.0, 0.5, 1.0, 1.5]) * TICK  # starts at the last setpoint's instant
    start = GuardState(0.0, np.zeros(6), np.zeros(3))
    res = SetpointGuard(LUMPED, TICK).apply(SetpointHorizon(t, pose), start)
    assert res.faults == ()
    np.testing.assert_allclose(res.horizon.twist[:, 2], 1e-5 / TICK)
