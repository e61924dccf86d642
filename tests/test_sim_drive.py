"""The lumped plants' feedforward drive (sim/drive.py) against an independent integration."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.plant import SetpointHorizon
from sim.drive import DriveState, _first_order, suspension_lead

H = 1e-3


@settings(max_examples=30, deadline=None)
@given(st.floats(0.3, 0.999), st.floats(-1, 1), st.integers(1, 1500))
def test_convolution_equals_the_recursion(alpha: float, w0: float, n: int) -> None:
    u = np.sin(np.arange(n) * 0.05) + 0.3
    w_loop = np.empty(n)
    prev = w0
    for k in range(n):
        prev = alpha * prev + (1 - alpha) * (u[k - 1] if k else u[0])
        w_loop[k] = prev
    np.testing.assert_allclose(_first_order(u, w0, alpha), w_loop, atol=1e-10)


def _plate(
    zm: np.ndarray,
    zmd: np.ndarray,
    k_s: float,
    d_s: float,
    m_p: float,
    z0: float = 0.0,
    v0: float = 0.0,
    sub: int = 50,
) -> np.ndarray:
    """m_p z'' = k_s (z_m - z) + d_s (z_m' - z'), middle plate held per tick, fine RK4."""
    z, v = z0, v0
    out = np.empty(len(zm))
    dt = H / sub
    for k in range(len(zm)):
        f0 = k_s * float(zm[k]) + d_s * float(zmd[k])

        def acc(zz: float, vv: float, f0: float = f0) -> float:
            return (f0 - k_s * zz - d_s * vv) / m_p

        for _ in range(sub):
            k1z, k1v = v, acc(z, v)
            k2z, k2v = v + 0.5 * dt * k1v, acc(z + 0.5 * dt * k1z, v + 0.5 * dt * k1v)
            k3z, k3v = v + 0.5 * dt * k2v, acc(z + 0.5 * dt * k2z, v + 0.5 * dt * k2v)
            k4z, k4v = v + dt * k3v, acc(z + dt * k3z, v + dt * k3v)
            z += dt * (k1z + 2 * k2z + 2 * k3z + k4z) / 6
            v += dt * (k1v + 2 * k2v + 2 * k3v + k4v) / 6
        out[k] = z
    return out


def _smooth_move(n: int = 600) -> SetpointHorizon:
    t = H * np.arange(1, n + 1, dtype=np.float64)
    s = np.clip((t - 0.05) / 0.3, 0, 1)
    z = 0.03 * (10 * s**3 - 15 * s**4 + 6 * s**5)
    zd = 0.03 * (30 * s**2 - 60 * s**3 + 30 * s**4) / 0.3 * ((t > 0.05) & (t < 0.35))
    pose, twist = np.zeros((n, 6)), np.zeros((n, 6))
    pose[:, 2], twist[:, 2] = z, zd
    return SetpointHorizon(t, pose, twist)


def test_inverted_suspension_makes_the_plate_track() -> None:
    k_s, d_s, m_p = 1500.0, 10.0, 10.0  # table 3.1's softest, least damped corner
    hz = _smooth_move()
    z_m, zd_m, _ = suspension_lead(
        hz.t, hz.pose[:, 2], hz.twist[:, 2], DriveState.at_rest(), k_s, d_s, m_p
    )
    z = _plate(z_m, zd_m, k_s, d_s, m_p)
    direct = _plate(hz.pose[:, 2], hz.twist[:, 2], k_s, d_s, m_p)
    err = np.abs(z - hz.pose[:, 2]).max()
    assert err < 2e-4
    assert np.abs(direct - hz.pose[:, 2]).max() > 20 * err


def test_deviation_is_pulled_back_critically_damped() -> None:
    k_s, d_s, m_p, omega = 2000.0, 20.0, 10.0, 20.0
    n = 400
    t = H * np.arange(1, n + 1, dtype=np.float64)
    hz = SetpointHorizon(t, np.zeros((n, 6)), np.zeros((n, 6)))
    z0, v0 = -0.003, -0.04  # what a contact leaves behind
    z_m, zd_m, _ = suspension_lead(
        t, hz.pose[:, 2], hz.twist[:, 2], DriveState.at_rest(), k_s, d_s, m_p, (z0, v0), 0.0, omega
    )
    z = _plate(z_m, zd_m, k_s, d_s, m_p, z0, v0)
    s = t
    c1 = v0 + omega * z0
    expected = (z0 + c1 * s) * np.exp(-omega * s)
    # the first 20 ms follow the critically damped decay; by the next impact (>= 0.3 s)
    # what is left is a small fraction of the ringing the contact would leave
    first = t <= 0.02
    assert np.abs(z[first] - expected[first]).max() < 0.15 * abs(z0)
    after = t > 0.3
    ringing = _plate(np.zeros(n), np.zeros(n), k_s, d_s, m_p, z0, v0)
    residual, left_alone = np.abs(z[after]).max(), np.abs(ringing[after]).max()
    assert residual < 0.1 * left_alone


@pytest.mark.parametrize("alpha", [0.905, 0.5, 0.999, 1e-3, 1e-9])
def test_lead_filter_is_the_one_pole_recursion(alpha: float) -> None:
    """The block-wise closed form equals the recursion run by scipy's lfilter (to 1e-14),
    for poles from nearly 1 (slow) to nearly 0, over several blocks."""
    from scipy.signal import lfilter

    u = np.random.default_rng(1).normal(size=1500)
    w0 = 0.3
    src = np.concatenate(([u[0]], u[:-1]))
    ref, _ = lfilter([1 - alpha], [1, -alpha], src, zi=[alpha * w0])
    np.testing.assert_allclose(_first_order(u, w0, alpha), ref, rtol=0, atol=1e-14)


def _bits(x: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(x, dtype=np.float64).view(np.uint64)


@pytest.mark.parametrize("alpha", [math.exp(-0.1), math.exp(-0.05), math.exp(-0.15), 0.37, 0.999])
def test_numpys_power_gives_the_same_bits_at_every_length(alpha: float) -> None:
    """_first_order raises alpha to 0 .. L - 1 for each horizon's own length; a sample
    of the drive is then a function of the inputs before it only if numpy's power (its
    SIMD loops and their tails) gives alpha ** j the same bits in every length of array.
    The alphas: exp(-h k_s / d_s) of table 3.1's suspensions, and two others."""
    full = alpha ** np.arange(5000, dtype=np.float64)
    for n in [*range(1, 130), 255, 256, 257, 511, 944, 1000, 1023, 1024, 1025, 4097]:
        part = alpha ** np.arange(n, dtype=np.float64)
        np.testing.assert_array_equal(_bits(part), _bits(full[:n]), err_msg=f"length {n}")
    # an array that starts off the SIMD alignment, as a view
    np.testing.assert_array_equal(_bits(alpha ** np.arange(5000.0)[3:700]), _bits(full[3:700]))


@pytest.mark.parametrize("alpha", [math.exp(-0.1), 0.37])
def test_the_lead_filter_is_causal_to_the_bit(alpha: float) -> None:
    """A prefix of the input gives the same bits as the prefix of the output (one block
    at exp(-0.1); several of 578 ticks at 0.37), so a horizon cut short or extended
    leaves the drive's earlier ticks as they were."""
    u = np.random.default_rng(2).normal(size=1500)
    w = _first_order(u, 0.3, alpha)
    for m in (1, 2, 7, 100, 577, 578, 579, 999, 1156, 1157):
        np.testing.assert_array_equal(_bits(_first_order(u[:m], 0.3, alpha)), _bits(w[:m]))
