"""Impact detection from the contact force (thesis sections 3.4 and 5.5).

Input: :class:`app.plant.PlatformStates` batches; the force on the ball is ``F = -Fz`` of
the wrench the ball exerts on the platform, the location follows from the moments about
the surface centre (``Mx = y Fz``, ``My = -x Fz``, so ``x = My / F``, ``y = -Mx / F``).

Output events:

- :class:`ImpactStart` on the first sample whose baseline-corrected force exceeds the
  threshold (the backward estimate needs the contact start at once);
- :class:`Impact` once the force has stayed below the threshold for ``pad`` samples.

Parameters: ``threshold`` (N), ``onset`` (N), ``pad`` (samples added at both ends, thesis: 5),
``baseline_samples`` (thesis: 40; the baseline is their mean, taken just before the
padded start, and subtracted), ``split_ratio`` (double peak: see below), ``tick`` (s),
``noise_factor`` (the onset level's floor in noise standard deviations, see below).

Timing: the threshold detects; the extent comes from a lower ``onset`` level (default a
fifth of the threshold): with ``sample_interval="instant"`` (a sampled force: the contact
began within the tick before the first sample above the onset level and ended within the
tick after the last) the contact is taken to begin half a tick before the first and to
end half a tick after the last; with ``"next"`` (each sample the mean force over the tick
after it, as the simulators deliver it) both lie within that sample's tick, half a tick
after it; ``"previous"`` likewise before it. A smooth rise (a real ball, Hertz-like)
crosses a 1 N threshold later than it begins; the onset level keeps that delay small.
The onset level is raised, per contact, to ``noise_factor`` times the force's standard
deviation over the baseline window (capped at the threshold): below it, noise alone
crosses the level, and every padding sample that does so would stretch the contact (the
T-Flex's torque noise, 18.5 Nmm, is about 0.2 N at the platform: at a 0.2 N onset 16 % of
the samples, so most contacts ended 1-5 ms late; measured on hexapod-1d).
``T = t_end - t_start`` is the time base of the gravity term; the impulse is the padded
sum ``J = Σ (F - b) h``. The detector also reports the impulse's first moment
``∫ (t_end - t) (F - b) dt``: with it the estimator integrates the ball's motion over the
contact (where the ball leaves the platform, compression included).

The platform's tilt the impulse saw: the force-weighted mean of the platform's rotation
vector over the samples above the threshold, ``θ̄ = Σ f θ(t_k + c) / Σ f`` (``c`` the
centre of each sample's interval, as for the impulse moment). A platform that gives way
under the off-centre push (a servo's finite stiffness) turns during the contact; the
frictionless impulse is along the normal at each instant, so its direction is that of
``θ̄`` to first order, not of the tilt at the contact start (derived: ``∫ f n(θ(t)) dt
= n(θ̄) ∫ f dt`` up to the square of the turn).

Merged bounces (late, low bounces) are never summed silently:

- the force dips below the threshold and rises over it again within the padding: the
  first impact ends at its last sample over the threshold and a second one starts;
- two peaks without a dip below the threshold: when the force, after a valley lower than
  ``split_ratio`` times the first peak, rises to more than the valley / ``split_ratio``,
  the first impact ends at the valley and the second starts right after it.

Both halves of such a pair carry ``merged=True``. The block works across batch
boundaries; batches of one sample and of thousands give identical events (the idle scan
is vectorised, but each candidate is confirmed with an exactly rounded baseline sum, so
the result does not depend on where a batch starts).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from app.plant import FloatArray, PlatformStates

_IDLE, _CONTACT, _TAIL = 0, 1, 2
_CHUNK = 32  # contact samples converted to floats at a time (a contact: ~20 plus the pad)
_FEW = 8  # idle scan: candidates confirmed one by one before the means are formed

_Rot = tuple[float, float, float]


def _signal(states: PlatformStates, a: int, b: int) -> FloatArray:
    """Rows ``a..b-1`` of the detector's signal: t, F, Mx, My, Fx, Fy, Mz (the ball's
    force, the negated platform force; the moments as measured)."""
    w = states.wrench[a:b]
    out = np.empty((len(w), 7))
    out[:, 0] = states.t[a:b]
    np.negative(w[:, 2], out=out[:, 1])
    out[:, 2:4] = w[:, 3:5]
    np.negative(w[:, 0:2], out=out[:, 4:6])
    out[:, 6] = w[:, 5]
    return out


@dataclass(frozen=True, slots=True)
class _Chunk:
    """Samples ``a..b-1`` of a batch as the contact loop reads them: the signal rows as
    Python floats, and per sample what the accumulator may keep, computed in one go.
    The arrays are private to the chunk and never written (the accumulator keeps rows of
    them)."""

    sig: FloatArray  # (m, 7) signal rows: t, F, Mx, My, Fx, Fy, Mz (see _signal)
    rows: list[list[float]]  # the same as floats
    i0: int  # batch index of rows[0]
    end_pose: FloatArray  # pose + twist * off1: the pose at a contact end
    next_pose: FloatArray  # pose + twist * off0: the pose at a split second contact's start
    twist: FloatArray  # a copy of the twist rows
    rot: list[list[float]]  # rotation vector at each sample's impulse centre, θ + ω c

    @staticmethod
    def of(
        states: PlatformStates, sig: FloatArray, a: int, off0: float, off1: float, c: float
    ) -> _Chunk:
        """The chunk of the samples from ``a`` whose signal rows are ``sig``."""
        b = a + len(sig)
        pose = states.pose[a:b]
        twist = states.twist[a:b].copy()
        # pose + twist * offset, once per distinct offset (with "next" all three are equal)
        end_pose = pose + twist * off1
        next_pose = end_pose if off0 == off1 else pose + twist * off0
        at_c = end_pose if c == off1 else next_pose if c == off0 else pose + twist * c
        return _Chunk(
            sig=sig,
            rows=sig.tolist(),
            i0=a,
            end_pose=end_pose,
            next_pose=next_pose,
            twist=twist,
            rot=at_c[:, 3:6].tolist(),
        )


@dataclass(frozen=True, slots=True)
class ImpactStart:
    """The force crossed the threshold: a contact began at ``t_start``."""

    t_start: float
    pose: FloatArray  # (6,) platform pose at the contact start
    twist: FloatArray  # (6,)
    baseline: float  # force baseline subtracted, N
    merged: bool  # the second half of a merged pair (no flight before it)


@dataclass(frozen=True, slots=True)
class Impact:
    """A completed contact: the measurements of thesis section 3.4."""

    t_start: float
    t_end: float
    impulse: float  # padded Σ (F - baseline) h, N s (measured, before any gain correction)
    impulse_moment: float  # ∫ (t_end - t) (F - baseline) dt, N s²
    peak: float  # N, baseline removed
    location: tuple[float, float]  # (x, y) of the contact on the platform, m
    pose_start: FloatArray
    twist_start: FloatArray
    pose_end: FloatArray
    twist_end: FloatArray
    merged: bool
    baseline: float
    impulse_xy: tuple[float, float] = (0.0, 0.0)  # padded Σ of the ball's Fx, Fy times h
    impulse_moment_xy: tuple[float, float] = (0.0, 0.0)  # ∫ (t_end - t) F_x,y dt
    force_sum: tuple[float, float, float] = (0.0, 0.0, 1.0)  # Σ ball force over threshold
    moment_sum: tuple[float, float, float] = (0.0, 0.0, 0.0)  # Σ (Mx, My, Mz) over it
    tilt_mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Force-weighted platform rotation vector over the contact (module docstring)."""

    @property
    def duration(self) -> float:
        return self.t_end - self.t_start


@dataclass(slots=True)
class _Acc:
    """Accumulators of the contact in progress (copied at the start of every step, so the
    states a step was given stay as they were)."""

    t_first: float  # first sample over the threshold (reference of s_ft)
    t_last: float  # last sample over the threshold
    t_on0: float  # first sample of the contact over the onset level
    t_on1: float  # last sample over the onset level
    baseline: tuple[float, ...]  # (6,) F, Mx, My, Fx, Fy, Mz
    onset: float = 0.0  # this contact's onset level (raised above the noise), N
    s_f: float = 0.0  # Σ f over every sample of the contact, pads included
    s_ft: float = 0.0  # Σ f (t - t_first)
    a_f: float = 0.0  # Σ f over the samples above the threshold
    a_mx: float = 0.0
    a_my: float = 0.0
    # sideways (2D/3D): the ball's horizontal force, padded sums and first moments, and the
    # above-threshold sums of the horizontal force and of Mz (for the location on a tilt)
    s_fx: float = 0.0
    s_fy: float = 0.0
    s_fxt: float = 0.0
    s_fyt: float = 0.0
    a_fx: float = 0.0
    a_fy: float = 0.0
    a_mz: float = 0.0
    a_rot: _Rot = (0.0, 0.0, 0.0)  # Σ f θ, threshold on
    peak: float = 0.0
    pose_start: FloatArray = field(default_factory=lambda: np.zeros(6))
    twist_start: FloatArray = field(default_factory=lambda: np.zeros(6))
    pose_end: FloatArray = field(default_factory=lambda: np.zeros(6))
    twist_end: FloatArray = field(default_factory=lambda: np.zeros(6))
    merged: bool = False
    tail: int = 0
    # double-peak tracking: the lowest point after the peak, and the sums up to it
    valley: float = math.inf
    valley_snap: tuple[float, ...] = ()
    valley_rot: _Rot = (0.0, 0.0, 0.0)
    valley_pose: FloatArray | None = None
    valley_twist: FloatArray | None = None
    next_pose: FloatArray | None = None
    next_twist: FloatArray | None = None
    after_valley_max: float = 0.0
    want_next: bool = False


@dataclass(frozen=True, slots=True)
class DetectorState:
    """Everything the detector carries from one batch to the next."""

    hist: FloatArray  # (<= baseline_samples + pad, 7): t, F, Mx, My, Fx, Fy (ball's), Mz
    n_clean: int  # trailing samples of ``hist`` that belong to no contact
    phase: int
    last_baseline: tuple[float, ...]  # (6,) used when too few clean samples precede a contact
    acc: _Acc | None
    warm: bool = False  # a full baseline window has been seen (before it: no detection)
    last_noise: float = 0.0  # force std of the last baseline window, N

    @staticmethod
    def initial() -> DetectorState:
        return DetectorState(np.zeros((0, 7)), 0, _IDLE, (0.0,) * 6, None, False, 0.0)

    @property
    def in_contact(self) -> bool:
        return self.phase != _IDLE


@dataclass(frozen=True, slots=True)
class DetectorOutput:
    state: DetectorState
    events: tuple[ImpactStart | Impact, ...]
    consumed: int
    """Samples processed from ``start``: all of them, or up to and including the sample
    that completed an :class:`Impact`."""


class ImpactDetector:
    """Threshold, padding and baseline on the contact force; see the module docstring."""

    def __init__(
        self,
        threshold: float,
        pad: int,
        baseline_samples: int,
        tick: float,
        split_ratio: float = 0.6,
        onset: float | None = None,
        sample_interval: Literal["instant", "next", "previous"] = "instant",
        noise_factor: float = 4.0,
    ) -> None:
        if threshold <= 0 or pad < 0 or baseline_samples < 1 or tick <= 0:
            raise ValueError(
                f"impact detector: threshold {threshold} N, pad {pad}, "
                f"baseline_samples {baseline_samples}, tick {tick} s"
            )
        if not 0.0 < split_ratio < 1.0:
            raise ValueError(f"impact detector: split_ratio {split_ratio} not in (0, 1)")
        self.threshold = threshold
        self.pad = pad
        self.B = baseline_samples
        self.h = tick
        self.split_ratio = split_ratio
        self.onset = threshold / 5.0 if onset is None else onset
        if not 0.0 < self.onset <= threshold:
            raise ValueError(f"impact detector: onset {self.onset} N not in (0, threshold]")
        if not (math.isfinite(noise_factor) and noise_factor >= 0.0):
            raise ValueError(f"impact detector: noise_factor {noise_factor} must be >= 0")
        # 4 sigma: a Gaussian noise sample exceeds it with probability 3e-5, so the
        # padding of a hundred contacts stretches one by noise about once an hour
        self.noise_factor = noise_factor
        self.H = baseline_samples + pad
        # what a force sample stands for: the force at its instant (a sampled signal, or
        # MuJoCo's single step: the force of the state at t_k, kicked in over the next
        # step), or the mean over the tick after (the simulators: t_k to t_k + h) or
        # before it. Offsets of the contact start and end from the first and last
        # sample over the onset, and the centre of each sample's impulse:
        h = tick
        self._off0, self._off1, self._c = {
            "instant": (-0.5 * h, 0.5 * h, 0.0),
            "next": (0.5 * h, 0.5 * h, 0.5 * h),
            "previous": (-0.5 * h, -0.5 * h, -0.5 * h),
        }[sample_interval]

    # ------------------------------------------------------------------ public
    def step(
        self, state: DetectorState, states: PlatformStates, start: int = 0, stop: int | None = None
    ) -> DetectorOutput:
        """Process samples ``start..stop-1`` of ``states``; stop early after an Impact.

        Idle, the samples up to the first one over the threshold are scanned at once;
        from there on each sample is handled as Python floats (:class:`_Chunk`), and the
        contact's samples enter the history in one push when the step ends (they are not
        clean, and nothing reads the history during a contact)."""
        n_all = len(states)
        stop = n_all if stop is None else min(stop, n_all)
        n = max(stop - start, 0)
        events: list[ImpactStart | Impact] = []
        hist = state.hist
        n_clean = state.n_clean
        phase = state.phase
        last_b = state.last_baseline
        last_noise = state.last_noise
        warm = state.warm
        chunk: _Chunk | None = None
        j = 0  # next row of ``chunk``
        if phase == _IDLE:
            cross = self._scan(hist, n_clean, states, start, start + n, last_b[0], warm)
            if cross is None:
                rows = _signal(states, max(start, start + n - self.H), start + n)
                hist, n_clean = self._push(hist, n_clean, rows, n, clean=True)
                new = DetectorState(hist, n_clean, phase, last_b, None, warm, last_noise)
                return DetectorOutput(new, (), n)
            # the samples before the crossing are clean history (the last H of them kept),
            # the first chunk of the contact begins at the crossing: one signal block
            a0 = max(start, start + cross - self.H)
            sig = _signal(states, a0, start + min(n, cross + _CHUNK))
            hist, n_clean = self._push(hist, n_clean, sig[: start + cross - a0], cross, clean=True)
            b = self._baseline(hist, n_clean, last_b)
            last_noise = self._noise(hist, n_clean, b, last_noise)
            last_b, warm = b, True
            onset = min(self.threshold, max(self.onset, self.noise_factor * last_noise))
            chunk = self._chunk(states, start + cross, start + n, sig[start + cross - a0 :])
            acc = self._open(hist, n_clean, chunk, b, states, merged=False, onset=onset)
            events.append(self._start_event(acc))
            phase = _CONTACT
            k_contact = cross  # first sample of the contact stretch (pushed at the end)
            k = cross + 1
            j = 1
        else:
            assert state.acc is not None
            acc = dataclasses.replace(state.acc)
            k_contact = k = 0
        closed = False
        thr = self.threshold
        while k < n:
            if chunk is None or j == len(chunk.rows):
                chunk, j = self._chunk(states, start + k, start + n), 0
            row = chunk.rows[j]
            f = row[1] - acc.baseline[0]
            k += 1
            j += 1
            if phase == _CONTACT:
                if f > thr:
                    split = self._above(acc, row, f, chunk, j - 1)
                    if split is not None:
                        first, acc = split
                        events.append(first)
                        events.append(self._start_event(acc))
                        break
                else:
                    self._add(acc, row, f, chunk, j - 1)
                    acc.tail = 1
                    phase = _TAIL
                    if acc.tail >= self.pad:
                        events.append(self._close(acc))
                        closed = True
                        break
            else:  # tail
                if f > thr:  # rose again within the padding: a second bounce
                    acc.merged = True
                    events.append(self._close(acc))
                    i = start + k - 1
                    acc = self._fresh(row, acc.baseline, states, i, merged=True, onset=acc.onset)
                    self._above(acc, row, f, chunk, j - 1)
                    events.append(self._start_event(acc))
                    phase = _CONTACT
                    break
                self._add(acc, row, f, chunk, j - 1)
                acc.tail += 1
                if acc.tail >= self.pad:
                    events.append(self._close(acc))
                    closed = True
                    break
        # the contact's samples (the last H of them; from the chunk when it holds them)
        lo, hi = max(start + k_contact, start + k - self.H), start + k
        if chunk is not None and chunk.i0 <= lo:
            rows = chunk.sig[lo - chunk.i0 : hi - chunk.i0]
        else:
            rows = _signal(states, lo, hi)
        hist, n_clean = self._push(hist, n_clean, rows, k - k_contact, clean=False)
        if closed:
            phase, acc_out = _IDLE, None
        else:
            acc_out = acc
        new = DetectorState(hist, n_clean, phase, last_b, acc_out, warm, last_noise)
        return DetectorOutput(new, tuple(events), k)

    def _chunk(
        self, states: PlatformStates, a: int, stop: int, sig: FloatArray | None = None
    ) -> _Chunk:
        """The next contact samples from batch index ``a`` (at most ``_CHUNK``, before
        ``stop``); ``sig``: their signal rows when already built."""
        if sig is None:
            sig = _signal(states, a, min(stop, a + _CHUNK))
        return _Chunk.of(states, sig, a, self._off0, self._off1, self._c)

    # ------------------------------------------------------------------ idle scan
    def _scan(
        self,
        hist: FloatArray,
        n_clean: int,
        states: PlatformStates,
        start: int,
        stop: int,
        last_b: float,
        warm: bool,
    ) -> int | None:
        """Index (from ``start``) of the first sample of ``states`` before ``stop`` over the
        threshold, or None. Until the first full baseline window (``warm``) no contact is
        detected: the force offset is unknown (a robot's model error can be several newtons).

        Sample ``k``'s baseline window ends ``pad`` samples before it and holds
        ``L_k = clip(n_clean + k - pad, 0, B)`` samples: none at first (the last baseline
        stands in), then growing from the first clean sample on, full from ``k_full`` on.
        Candidates first by a bound: every window is a mean of clean samples (or the last
        baseline), none below the least of them ``lo``, so only a force over
        ``lo + threshold`` can cross; a flat flight force leaves the contact's samples
        alone. When more pass (a noisy or drifting force), the candidates are those over
        each sample's own mean (:meth:`_over_means`). Each candidate is confirmed with an
        exactly rounded sum."""
        m = max(stop - start, 0)
        if m == 0:
            return None
        H, pad, B = len(hist), self.pad, self.B
        full = np.empty(H + m)  # the force: history, then the new samples
        full[:H] = hist[:, 1]
        force = full[H:]
        np.negative(states.wrench[start:stop, 2], out=force)
        k_pos = min(max(pad - n_clean + 1, 0), m)  # first sample with a window (L > 0)
        k_full = min(max(B + pad - n_clean, k_pos), m)  # first sample with a full window
        k0 = 0 if warm else k_full  # before warm: only samples with a full window
        if k0 >= m:
            return None
        # the bound (NaN samples left out: no sample crosses over them), lowered by far
        # more than the exact means' rounding (a few ulps)
        lo = float(np.fmin.reduce(full[H - n_clean :]))
        if k_pos > 0:
            lo = min(lo, last_b)
        lo -= 1e-9 * (1.0 + abs(lo))
        cand = (k0 + (force[k0:] - lo > self.threshold).nonzero()[0]).tolist()
        for jj in cand[:_FEW]:
            if self._crosses(full, H, n_clean, jj, last_b):
                return jj
        if len(cand) <= _FEW:
            return None
        # many false candidates (a noisy or drifting force): those over their own means
        k1 = cand[_FEW]
        over = self._over_means(full, H, n_clean, m, k_pos, k_full, last_b)
        for jj in (k1 + over[k1:].nonzero()[0]).tolist():
            if self._crosses(full, H, n_clean, jj, last_b):
                return jj
        return None

    def _crosses(self, full: FloatArray, H: int, n_clean: int, k: int, last_b: float) -> bool:
        """Whether new sample ``k`` (``full[H + k]``) exceeds the exactly rounded mean of its
        baseline window (:meth:`_scan`) by more than the threshold."""
        L = min(max(n_clean + k - self.pad, 0), self.B)
        if L > 0:
            e = H + k - self.pad
            b = math.fsum(full[e - L : e].tolist()) / L
        else:
            b = last_b
        return float(full[H + k]) - b > self.threshold

    def _over_means(
        self,
        full: FloatArray,
        H: int,
        n_clean: int,
        m: int,
        k_pos: int,
        k_full: int,
        last_b: float,
    ) -> np.ndarray:
        """Which of the ``m`` new samples (``full[H:]``, after ``H`` of history) exceed
        their window's mean by the threshold, within a small tolerance for the rounding
        of the means taken as differences of cumulative sums over plain slices (a superset
        of the crossings, see :meth:`_scan`)."""
        pad, B = self.pad, self.B
        c = np.zeros(H + m + 1)
        np.add.accumulate(full, out=c[1:])  # np.cumsum's own loop, without its wrapper
        e0 = H - pad  # window end of sample 0 (exclusive, in ``full``)
        base = np.empty(m)
        base[:k_pos] = last_b  # no window: the last baseline
        if k_pos < k_full:  # a growing window, from the first clean sample on
            L = np.arange(n_clean - pad + k_pos, n_clean - pad + k_full)
            base[k_pos:k_full] = (c[e0 + k_pos : e0 + k_full] - c[H - n_clean]) / L
        if k_full < m:  # full windows: e - B >= n_clean + k - pad - B >= 0
            base[k_full:] = (c[e0 + k_full : e0 + m] - c[e0 + k_full - B : e0 + m - B]) / B
        tol = 1e-6 * (1.0 + np.abs(base))
        over: np.ndarray = full[H:] - base > self.threshold - tol
        return over

    def _push(
        self, hist: FloatArray, n_clean: int, rows: FloatArray, count: int, clean: bool
    ) -> tuple[FloatArray, int]:
        """Append ``count`` samples to the history, which keeps its last ``H`` rows;
        ``rows``: their signal rows, at least the last ``min(count, H)``; ``clean``: they
        belong to no contact."""
        if count <= 0:
            return hist, n_clean
        hist = np.concatenate((hist, rows))[-self.H :]
        n_clean = min(n_clean + count, self.H) if clean else 0
        return hist, n_clean

    def _window(self, hist: FloatArray, n_clean: int) -> FloatArray:
        """The baseline window: the clean samples (up to ``baseline_samples``) just before
        the padded start (possibly none)."""
        L = max(min(n_clean - self.pad, self.B), 0)
        e = len(hist) - self.pad
        return hist[e - L : e]

    def _baseline(
        self, hist: FloatArray, n_clean: int, last_b: tuple[float, ...]
    ) -> tuple[float, ...]:
        """Exact mean of the baseline window, per signal column; ``last_b`` when it is empty."""
        seg = self._window(hist, n_clean)
        L = len(seg)
        if L == 0:
            return last_b
        return tuple(math.fsum(col) / L for col in seg[:, 1:7].T.tolist())

    def _noise(self, hist: FloatArray, n_clean: int, b: tuple[float, ...], last: float) -> float:
        """Standard deviation of the force over the baseline window (about its mean
        ``b[0]``); ``last`` with fewer than two samples in it."""
        seg = self._window(hist, n_clean)
        if len(seg) <= 1:
            return last
        d = seg[:, 1] - b[0]
        return math.sqrt(math.fsum((d * d).tolist()) / len(seg))

    # ------------------------------------------------------------------ contact
    def _fresh(
        self,
        row: list[float],
        b: tuple[float, ...],
        states: PlatformStates,
        i: int,
        merged: bool,
        t_on0: float | None = None,
        onset: float | None = None,
    ) -> _Acc:
        t_i = row[0]
        t0 = t_i if t_on0 is None else t_on0
        pose = states.pose[i] + states.twist[i] * (t0 + self._off0 - t_i)
        return _Acc(
            t_first=t_i,
            t_last=t_i,
            t_on0=t0,
            t_on1=t_i,
            baseline=b,
            onset=self.onset if onset is None else onset,
            pose_start=pose,
            twist_start=states.twist[i].copy(),
            pose_end=pose,
            twist_end=states.twist[i].copy(),
            merged=merged,
        )

    def _open(
        self,
        hist: FloatArray,
        n_clean: int,
        chunk: _Chunk,
        b: tuple[float, ...],
        states: PlatformStates,
        merged: bool,
        onset: float,
    ) -> _Acc:
        """The contact that crosses the threshold at ``chunk``'s first sample, with the
        padding samples before it from the history."""
        npre = min(self.pad, n_clean, len(hist))
        pre = hist[len(hist) - npre :].tolist()
        row = chunk.rows[0]
        t_on0 = row[0]
        for r in reversed(pre):  # the rise began where the force last was below the onset
            if r[1] - b[0] <= onset:
                break
            t_on0 = r[0]
        acc = self._fresh(row, b, states, chunk.i0, merged, t_on0, onset)
        for r in pre:
            self._add(acc, r, r[1] - b[0])
        self._above(acc, row, row[1] - b[0], chunk, 0)
        return acc

    def _add(
        self, acc: _Acc, row: list[float], f: float, chunk: _Chunk | None = None, j: int = 0
    ) -> None:
        """Add a sample (``f`` its baseline-corrected force) to the padded sums; with the
        sample's ``chunk`` (not a padding sample from the history) it may end the contact."""
        t = row[0]
        b = acc.baseline
        dt = t - acc.t_first
        acc.s_f += f
        acc.s_ft += f * dt
        fx = row[4] - b[3]
        fy = row[5] - b[4]
        acc.s_fx += fx
        acc.s_fy += fy
        acc.s_fxt += fx * dt
        acc.s_fyt += fy * dt
        if chunk is not None and f > acc.onset and t >= acc.t_on1:
            acc.t_on1 = t
            acc.pose_end = chunk.end_pose[j]
            acc.twist_end = chunk.twist[j]

    def _above(
        self, acc: _Acc, row: list[float], f: float, chunk: _Chunk, j: int
    ) -> tuple[Impact, _Acc] | None:
        """Add a sample over the threshold (row ``j`` of ``chunk``); returns (first impact,
        second contact) when it confirms a double peak."""
        self._add(acc, row, f, chunk, j)
        b = acc.baseline
        acc.a_f += f
        acc.a_mx += row[2] - b[1]
        acc.a_my += row[3] - b[2]
        acc.a_fx += row[4] - b[3]
        acc.a_fy += row[5] - b[4]
        acc.a_mz += row[6] - b[5]
        rx, ry, rz = chunk.rot[j]
        ax, ay, az = acc.a_rot
        acc.a_rot = (ax + f * rx, ay + f * ry, az + f * rz)
        acc.t_last = row[0]
        if acc.want_next:
            acc.next_pose = chunk.next_pose[j]
            acc.next_twist = chunk.twist[j]
            acc.want_next = False
        if f > acc.peak:
            acc.peak = f
            acc.valley = math.inf
            return None
        if f < acc.valley:
            acc.valley = f
            acc.valley_snap = (
                acc.s_f,
                acc.s_ft,
                acc.a_f,
                acc.a_mx,
                acc.a_my,
                acc.t_last,
                acc.s_fx,
                acc.s_fy,
                acc.s_fxt,
                acc.s_fyt,
                acc.a_fx,
                acc.a_fy,
                acc.a_mz,
            )
            acc.valley_rot = acc.a_rot
            acc.valley_pose = acc.pose_end
            acc.valley_twist = acc.twist_end
            acc.after_valley_max = 0.0
            acc.want_next = True
            return None
        acc.after_valley_max = max(acc.after_valley_max, f)
        r = self.split_ratio
        if acc.valley < r * acc.peak and f > acc.valley / r:
            return self._split(acc)
        return None

    def _split(self, acc: _Acc) -> tuple[Impact, _Acc]:
        s_f, s_ft, a_f, a_mx, a_my, t_v, s_fx, s_fy, s_fxt, s_fyt, a_fx, a_fy, a_mz = (
            acc.valley_snap
        )
        a_rot = acc.valley_rot
        assert acc.valley_pose is not None and acc.valley_twist is not None
        assert acc.next_pose is not None and acc.next_twist is not None
        first = dataclasses.replace(
            acc,
            s_f=s_f,
            s_ft=s_ft,
            a_f=a_f,
            a_mx=a_mx,
            a_my=a_my,
            s_fx=s_fx,
            s_fy=s_fy,
            s_fxt=s_fxt,
            s_fyt=s_fyt,
            a_fx=a_fx,
            a_fy=a_fy,
            a_mz=a_mz,
            a_rot=a_rot,
            t_last=t_v,
            t_on1=t_v,
            pose_end=acc.valley_pose,
            twist_end=acc.valley_twist,
            merged=True,
        )
        t2 = t_v + self.h
        sF2 = acc.s_f - s_f
        second = _Acc(
            t_first=t2,
            t_last=acc.t_last,
            t_on0=t2,
            t_on1=acc.t_on1,
            baseline=acc.baseline,
            onset=acc.onset,
            s_f=sF2,
            s_ft=(acc.s_ft - s_ft) - (t2 - acc.t_first) * sF2,
            a_f=acc.a_f - a_f,
            a_mx=acc.a_mx - a_mx,
            a_my=acc.a_my - a_my,
            s_fx=acc.s_fx - s_fx,
            s_fy=acc.s_fy - s_fy,
            s_fxt=(acc.s_fxt - s_fxt) - (t2 - acc.t_first) * (acc.s_fx - s_fx),
            s_fyt=(acc.s_fyt - s_fyt) - (t2 - acc.t_first) * (acc.s_fy - s_fy),
            a_fx=acc.a_fx - a_fx,
            a_fy=acc.a_fy - a_fy,
            a_mz=acc.a_mz - a_mz,
            a_rot=(acc.a_rot[0] - a_rot[0], acc.a_rot[1] - a_rot[1], acc.a_rot[2] - a_rot[2]),
            peak=acc.after_valley_max,
            pose_start=acc.next_pose,
            twist_start=acc.next_twist,
            pose_end=acc.pose_end,
            twist_end=acc.twist_end,
            merged=True,
        )
        return self._close(first), second

    def _close(self, acc: _Acc) -> Impact:
        h = self.h
        t_start = acc.t_on0 + self._off0
        t_end = acc.t_on1 + self._off1
        c = self._c
        moment = h * ((t_end - acc.t_first - c) * acc.s_f - acc.s_ft)
        loc = (acc.a_my / acc.a_f, -acc.a_mx / acc.a_f) if acc.a_f > 0 else (0.0, 0.0)
        a_f = acc.a_f
        if a_f > 0:
            tilt = (acc.a_rot[0] / a_f, acc.a_rot[1] / a_f, acc.a_rot[2] / a_f)
        else:
            ps = acc.pose_start
            tilt = (float(ps[3]), float(ps[4]), float(ps[5]))
        return Impact(
            t_start=t_start,
            t_end=t_end,
            impulse=h * acc.s_f,
            impulse_moment=moment,
            peak=acc.peak,
            location=loc,
            pose_start=acc.pose_start,
            twist_start=acc.twist_start,
            pose_end=acc.pose_end,
            twist_end=acc.twist_end,
            merged=acc.merged,
            baseline=acc.baseline[0],
            impulse_xy=(h * acc.s_fx, h * acc.s_fy),
            impulse_moment_xy=(
                h * ((t_end - acc.t_first - c) * acc.s_fx - acc.s_fxt),
                h * ((t_end - acc.t_first - c) * acc.s_fy - acc.s_fyt),
            ),
            force_sum=(acc.a_fx, acc.a_fy, acc.a_f),
            moment_sum=(acc.a_mx, acc.a_my, acc.a_mz),
            tilt_mean=tilt,
        )

    def _start_event(self, acc: _Acc) -> ImpactStart:
        return ImpactStart(
            t_start=acc.t_on0 + self._off0,
            pose=acc.pose_start,
            twist=acc.twist_start,
            baseline=acc.baseline[0],
            merged=acc.merged,
        )
