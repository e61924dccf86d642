"""The simulated T-Flex's sensors and plant faults: true samples -> what the robot reports.

Sensors (thesis 5.1): encoders quantised at 13 nrad; torque quantised at 6 Nmm with
18.5 Nmm RMS noise, the noise a hash of (seed, tick, axis), so recomputed ticks get the
same noise. Plant faults that act here (settable per scenario, all off by default):
``impulse_gain`` scales the contact's effect on the measured torques (0.69: the thesis's
31 % low impulse), ``model_drift`` a slow drift of the apparent Fz/Mz (the thesis's
Dahl-hysteresis offset), ``latency`` delays every sensor. (``tube_mass``, an unmodelled
swaying mass on the platform, is part of the MuJoCo model.)

The drive's signals in a drawn world (:mod:`sim.hexapod_world`; the nominal plant reports
the exact joint rate at the exact tick):

- joint rates as the drive computes them on its own clock: backward differences of its
  quantised encoder readings through a first-order low-pass at ``f_c``, discretised
  impulse-invariantly (``y_j = a y_{j-1} + (1 - a) x_j``, ``a = exp(-2 pi f_c T)``) and
  kept as its FIR truncation at ``a^K < 1e-9`` (K = 4 taps at 1 kHz), so a recomputed tick
  gets the same rate. The rate lags the true one by ``T/2 + a T/(1 - a)`` (0.5 ms plus
  0.0019 ms at 1 kHz, 0.76 ms at 250 Hz);
- sample-time jitter: the station's sample latches the drive's position and rate at
  ``t_j + eps_j`` (``eps`` N(0, sigma), clipped at 3 sigma, a hash of (seed, tick) like
  the noise) while it says ``t_j``: ``q_meas = Q(q(t_j) + eps_j qd(t_j))`` and the rate
  moved by ``eps_j`` along its own slope, first order in ``eps`` (20 us against a 1 ms
  tick); the torque's mean over the tick is left as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.plant import Fault, FloatArray, SampleBatch, Truth
from app.tflex.description import TFlexDescription
from app.tflex.kinematics import jacobian
from sim.hexapod_params import HexapodParams
from sim.hexapod_world import NOMINAL_BALL, NOMINAL_ROBOT, World


def hash_normal(seed: int, tick: FloatArray, n_axes: int, stream: int = 0) -> FloatArray:
    """Deterministic N(0, 1) per (seed, stream, tick, axis): splitmix64 + Box-Muller."""
    k: Any = np.asarray(tick, dtype=np.uint64)[:, None] * np.uint64(n_axes) + np.arange(
        n_axes, dtype=np.uint64
    )
    salt = (seed * 0x9E3779B97F4A7C15 + 0x632BE59BD9B4E019 + stream * 0xD1B54A32D192ED03) % (
        1 << 64
    )
    base = np.full(k.shape, salt, dtype=np.uint64)

    def mix(z: Any) -> Any:
        z = z + np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        return z ^ (z >> np.uint64(31))

    with np.errstate(over="ignore"):
        a = mix(base ^ (k * np.uint64(2)))
        b = mix(base ^ (k * np.uint64(2) + np.uint64(1)))
    u1 = ((a >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)
    u2 = ((b >> np.uint64(11)).astype(np.float64) + 0.5) / float(1 << 53)
    return np.asarray(np.sqrt(-2.0 * np.log(u1)) * np.cos(2.0 * np.pi * u2))


@dataclass
class TrueSamples:
    """Complete samples, one row each (true, noise-free signals)."""

    j: np.ndarray  # tick index
    state: FloatArray  # MuJoCo full physics state at t_j (the start of interval j)
    q: FloatArray
    qd: FloatArray
    tau: FloatArray  # true actuator torque, mean over the tick from t_j
    contact: FloatArray  # true normal force ball-plate, mean over the tick from t_j
    ball_pos: FloatArray
    ball_vel: FloatArray
    pose: FloatArray

    def __len__(self) -> int:
        return int(self.j.shape[0])

    def take(self, sel: slice | np.ndarray) -> TrueSamples:
        return TrueSamples(*(getattr(self, f)[sel] for f in SAMPLE_FIELDS))

    @staticmethod
    def cat(a: TrueSamples, b: TrueSamples) -> TrueSamples:
        return TrueSamples(*(np.concatenate([getattr(a, f), getattr(b, f)]) for f in SAMPLE_FIELDS))


SAMPLE_FIELDS = ("j", "state", "q", "qd", "tau", "contact", "ball_pos", "ball_vel", "pose")
"""The fields of :class:`TrueSamples`, in order."""


JITTER_STREAM = 1
"""hash_normal's stream of the sample-time jitter (the torque noise is stream 0)."""
NOMINAL_WORLD = World("nominal", NOMINAL_ROBOT, NOMINAL_BALL, 0.0, None)


def lowpass_taps(cutoff_hz: float, tick: float) -> FloatArray:
    """The drive's rate filter as FIR taps (module docstring): ``(1 - a) a^k``,
    ``k < K``, ``a^K < 1e-9``, normalised to a unit DC gain."""
    a = math.exp(-2.0 * math.pi * cutoff_hz * tick)
    n = max(1, math.ceil(math.log(1e-9) / math.log(a))) if a > 0.0 else 1
    w = (1.0 - a) * a ** np.arange(n, dtype=np.float64)
    return np.asarray(w / w.sum())


class HexapodSensors:
    """True samples -> what the T-Flex's sensors give (the module docstring)."""

    def __init__(
        self, params: HexapodParams, desc: TFlexDescription, world: World = NOMINAL_WORLD
    ) -> None:
        self.params = params
        self.desc = desc
        self.latency_ticks = round(params.latency / params.tick)
        self.jitter = world.sample_jitter if params.sample_jitter is None else params.sample_jitter
        f_c = world.qd_filter_hz if params.qd_filter_hz is None else params.qd_filter_hz
        self.taps: FloatArray | None = None if f_c is None else lowpass_taps(f_c, params.tick)
        self.history_ticks = 0 if self.taps is None else len(self.taps)
        """Samples before the oldest measured one that the rates read back."""
        J0 = jacobian(desc, np.zeros(6))
        # torques that make the sensed wrench drift along (Fz, Mz) = (1, 0.1) per unit
        self._drift_tau = -np.linalg.solve(J0.T, np.array([0, 0, 1.0, 0, 0, 0.1]))

    def measure(self, s: TrueSamples, kept: TrueSamples, faults: tuple[Fault, ...]) -> SampleBatch:
        """True samples ``s`` -> what the robot's sensors give (faults, latency, noise);
        ``kept``: every true sample the plant still keeps, which the latency reads back in."""
        p = self.params
        if len(s) == 0:
            return SampleBatch.empty(faults)
        src = s
        if self.latency_ticks > 0:
            idx = np.searchsorted(kept.j, np.maximum(s.j - self.latency_ticks, kept.j[0]))
            src = kept.take(idx)
        tau = self.faulty_tau(src) + hash_normal(p.seed, s.j, 6) * p.torque_noise
        if p.torque_resolution > 0:
            tau = np.round(tau / p.torque_resolution) * p.torque_resolution
        q = self.encoders(src)
        qd = src.qd.copy() if self.taps is None else self.drive_rate(src, kept)
        t = (s.j * p.tick).astype(np.float64)
        truth = Truth(s.ball_pos, s.ball_vel, s.contact, s.pose)
        return SampleBatch(t, q, qd, tau, faults, truth)

    def _jitter(self, j: np.ndarray) -> FloatArray:
        """The sample instants' offsets from their ticks, s, (n, 1)."""
        eps = np.clip(hash_normal(self.params.seed, j, 1, JITTER_STREAM), -3.0, 3.0)
        return np.asarray(eps * self.jitter)

    def _quantise(self, q: FloatArray) -> FloatArray:
        res = self.params.encoder_resolution
        return np.asarray(np.round(q / res) * res) if res > 0 else q

    def encoders(self, s: TrueSamples) -> FloatArray:
        """The encoders' readings: latched at the jittered instant, quantised."""
        q = s.q + self._jitter(s.j) * s.qd if self.jitter > 0.0 else s.q
        return self._quantise(q)

    def drive_rate(self, s: TrueSamples, kept: TrueSamples) -> FloatArray:
        """The drive's joint rate at each sample of ``s``: on the drive's own clock the
        low-passed backward differences of its quantised encoder readings at ticks ``j,
        j-1, ..., j-K`` (read in ``kept``; before its first sample the first one, as a
        robot at rest), latched with the sample at the jittered instant (first order:
        ``+ eps_j (r_j - r_{j-1}) / T``)."""
        taps = self.taps
        assert taps is not None
        src = TrueSamples.cat(kept, s) if len(kept) else s
        order = np.argsort(src.j, kind="stable")
        jj = src.j[order]
        q_all = self._quantise(src.q[order])
        lags = np.arange(len(taps) + 2)
        want = np.maximum(s.j[:, None] - lags[None, :], jj[0])
        idx = np.minimum(np.searchsorted(jj, want), len(jj) - 1)
        qh = q_all[idx]  # (n, K + 2, 6): q_j, q_{j-1}, ...
        diff = (qh[:, :-1] - qh[:, 1:]) / self.params.tick
        rate = np.einsum("k,nka->na", taps, diff[:, :-1])
        if self.jitter <= 0.0:
            return np.asarray(rate)
        before = np.einsum("k,nka->na", taps, diff[:, 1:])
        return np.asarray(rate + self._jitter(s.j) * (rate - before) / self.params.tick)

    def faulty_tau(self, s: TrueSamples) -> FloatArray:
        """The drives' torque with the plant faults: the contact's effect scaled by
        ``impulse_gain`` (its quasi-static torque is ``tau_c = -J^-T w_c``, derived in
        app.tflex.dynamics) and the model drift."""
        p = self.params
        tau = s.tau.copy()
        if p.impulse_gain != 1.0:
            n = len(s)
            J = jacobian(self.desc, s.pose)
            w = np.zeros((n, 6))
            w[:, 2] = -s.contact
            if p.ball == "plate":
                w[:, 3] = -s.ball_pos[:, 1] * s.contact
                w[:, 4] = s.ball_pos[:, 0] * s.contact
            tau_c = -np.linalg.solve(np.swapaxes(J, 1, 2), w[..., None])[..., 0]
            tau = tau + (p.impulse_gain - 1.0) * tau_c
        if p.model_drift != 0.0:
            tau = tau + (p.model_drift * s.j * p.tick)[:, None] * self._drift_tau
        return tau
