"""The lumped plants' setpoint schedule (sim/schedule.py), pure numpy: no MuJoCo here."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim.schedule import SetpointSchedule, tick_grid

H = 1e-3


def _schedule(limit: float = 0.1, axes: int = 1) -> SetpointSchedule:
    return SetpointSchedule(H, np.full(axes, limit))


def test_the_module_runs_without_mujoco() -> None:
    code = "import sys, sim.schedule; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_tick_grid_on_and_off_the_grid() -> None:
    t = np.arange(3, 8) * H
    assert tick_grid(H, t)[0] == 3
    assert tick_grid(H, t)[2] is True
    k0, ticks, on_grid = tick_grid(H, t + 0.4 * H)  # 3.4 .. 7.4 ms: ticks 4 .. 7
    assert k0 == 4 and not on_grid
    np.testing.assert_array_equal(ticks, np.arange(4, 8) * H)
    # a time a rounding error past a tick counts as that tick
    assert tick_grid(H, np.array([5 * H * (1 + 1e-15)]))[0] == 5


def test_before_any_write_it_holds_zero() -> None:
    s = _schedule(axes=2)
    u, ud, cl = s.window(0, 3)
    np.testing.assert_array_equal(u, np.zeros((4, 2)))
    np.testing.assert_array_equal(ud, 0.0)
    assert not cl.any() and len(s) == 0


def test_off_grid_horizon_is_interpolated_and_its_slope_is_the_rate() -> None:
    s = _schedule()
    t = np.array([2.5, 4.5, 6.5]) * H
    pose = np.array([[0.0], [0.02], [0.01]])
    assert s.write(t, pose, None) == 3
    u, ud, cl = s.window(0, 9)
    np.testing.assert_array_equal(u[3:7, 0], np.interp(np.arange(3, 7) * H, t, pose[:, 0]))
    np.testing.assert_array_equal(u[:3, 0], 0.0)  # the hold before, as it was
    np.testing.assert_array_equal(u[7:, 0], 0.01)  # the last pose held after
    slope = np.diff(pose[:, 0]) / np.diff(t)
    np.testing.assert_array_equal(ud[3:7, 0], [slope[0], slope[0], slope[1], slope[1]])
    np.testing.assert_array_equal(ud[7:, 0], 0.0)
    assert not cl.any()


def test_on_grid_horizon_is_its_own_interpolation_and_twist_its_rate() -> None:
    s = _schedule()
    t = np.arange(1, 6) * H
    pose = np.linspace(0.0, 0.04, 5)[:, None]
    twist = np.full((5, 1), 10.0)
    s.write(t, pose, twist)
    u, ud, _ = s.window(1, 6)
    np.testing.assert_array_equal(u[:5], pose)
    np.testing.assert_array_equal(ud[:4, 0], 10.0)
    np.testing.assert_array_equal(ud[4:, 0], 0.0)  # from the tick at t[-1] on: holding still


def test_the_clamp_is_flagged_with_rate_zero_and_a_clamped_hold_gets_its_own_row() -> None:
    s = _schedule(limit=0.05)
    t = np.arange(1, 5) * H
    pose = np.array([[0.0], [0.04], [0.08], [0.09]])
    s.write(t, pose, np.ones((4, 1)))
    assert len(s) == 6  # the hold at tick 0 stored, four rows and the flagged hold
    u, ud, cl = s.window(1, 7)
    np.testing.assert_array_equal(u[:, 0], [0.0, 0.04, 0.05, 0.05, 0.05, 0.05, 0.05])
    np.testing.assert_array_equal(cl[:, 0], [False, False, True, True, True, False, False])
    np.testing.assert_array_equal(ud[:2, 0], 1.0)
    np.testing.assert_array_equal(ud[2:, 0], 0.0)


def test_rows_before_a_new_horizon_stay_and_a_gap_holds_the_last_setpoint() -> None:
    s = _schedule()
    s.write(np.arange(1, 4) * H, np.array([[0.01], [0.02], [0.03]]), None)
    s.write(np.array([2 * H, 3 * H]), np.array([[-0.01], [-0.02]]), None)
    u, _, _ = s.window(1, 4)
    np.testing.assert_array_equal(u[:, 0], [0.01, -0.01, -0.02, -0.02])
    s.write(np.array([8 * H]), np.array([[0.05]]), None)  # beyond the stored rows
    u, _, _ = s.window(3, 9)
    np.testing.assert_array_equal(u[:, 0], [-0.02, -0.02, -0.02, -0.02, -0.02, 0.05, 0.05])


def test_a_horizon_before_the_first_row_restarts_the_schedule_there() -> None:
    s = _schedule()
    s.write(np.arange(5, 8) * H, np.full((3, 1), 0.01), None)
    assert s.first == 0  # the hold before tick 5 stored from the first row on
    s.forget_before(6)
    s.write(np.arange(2, 4) * H, np.full((2, 1), 0.02), None)
    assert s.first == 2 and len(s) == 2
    u, _, _ = s.window(2, 6)
    np.testing.assert_array_equal(u[:, 0], 0.02)


def test_forget_before_drops_rows_but_not_the_hold() -> None:
    s = _schedule()
    s.write(np.arange(1, 11) * H, np.linspace(0.0, 0.09, 10)[:, None], None)
    s.forget_before(6)
    assert s.first == 6 and len(s) == 5
    np.testing.assert_array_equal(s.at(6), [0.05])
    np.testing.assert_array_equal(s.at(20), [0.09])
    s.forget_before(100)
    assert len(s) == 0
    np.testing.assert_array_equal(s.at(3), [0.09])


def test_the_callers_arrays_are_left_alone() -> None:
    s = _schedule(limit=0.05)
    t = np.arange(1, 4) * H
    pose = np.array([[0.0], [0.1], [0.2]])
    twist = np.ones((3, 1))
    s.write(t, pose, twist)
    np.testing.assert_array_equal(pose[:, 0], [0.0, 0.1, 0.2])
    np.testing.assert_array_equal(twist, 1.0)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 30), st.integers(1, 12), st.floats(0.0, 0.99)),
        min_size=1,
        max_size=5,
    ),
    st.integers(0, 40),
    st.integers(0, 20),
)
def test_a_window_is_its_rows(writes: list[tuple[int, int, float]], k_from: int, span: int) -> None:
    """Whatever was written, row k of any window is the setpoint of tick k."""
    s = _schedule(limit=0.05, axes=2)
    for k0, n, phase in writes:
        t = (k0 + phase + np.arange(n)) * H
        pose = np.column_stack((np.sin(t * 300.0) * 0.08, np.cos(t * 200.0) * 0.03))
        s.write(t, pose, None)
    u, ud, cl = s.window(k_from, k_from + span)
    for i in range(span + 1):
        np.testing.assert_array_equal(u[i], s.at(k_from + i))
    assert np.all(np.abs(u) <= 0.05)
    assert not ud[cl].any()


@pytest.mark.parametrize("n", [1, 2])
def test_a_short_horizon_has_no_rate_after_its_end(n: int) -> None:
    s = _schedule()
    s.write(np.arange(1, n + 1) * H, np.full((n, 1), 0.02), None)
    _, ud, _ = s.window(0, 5)
    np.testing.assert_array_equal(ud, 0.0)
