"""Impact detection from the contact force (thesis sections 3.4 and 5.5).

Input: :class:`app.plant.PlatformStates` batches; the force on the ball is ``F = -Fz`` of
the wrench the ball exerts on the platform, the location follows from the moments about
the surface centre (``Mx = y Fz``, ``My = -x Fz``, so ``x = My / F``, ``y = -Mx / F``).

Output events (``app.bounce.events``, importable from here too):

- :class:`ImpactStart` on the first sample whose baseline-corrected force exceeds the
  threshold (the backward estimate needs the contact start at once);
- :class:`Impact` once the force has stayed below the threshold for ``pad`` samples.

Parameters: ``threshold`` (N), ``onset`` (N), ``pad`` (samples added at both ends,
thesis: 5), ``baseline_samples`` (thesis: 40; the baseline is their mean, taken just
before the padded start, and subtracted: ``app.bounce.baseline``), ``split_ratio`` (double
peak: see below), ``tick`` (s), ``noise_factor`` (the onset level's floor in noise
standard deviations, see below).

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

Hold-off: for ``holdoff`` samples after a contact's end a new one must exceed
``holdoff_threshold`` (at least the threshold). The platform's return stroke right after a
hit is its hardest acceleration; the station's inverse dynamics takes the drive's joint
rate as exact and the robot's link masses as the description's, and both errors grow
with the acceleration (a 5 us sample jitter moves the rate by ``eps qdd``, the differenced
acceleration by ``~0.7 %``): on hexapod-1d-realistic the force estimate then rises by up to
~2 N while the baseline window, emptied by the contact, has not caught up, and crossed the
1 N threshold 12-20 ms after the end (seed 2: a burst of false impacts lost the ball).
A ball that is really back within 30 ms flew under 4 mm; a firm second push (over 3 N)
is still detected, a fainter one is taken for the estimate's error.

Merged bounces (late, low bounces) are never summed silently:

- the force dips below the threshold and rises over it again within the padding: the
  first impact ends at its last sample over the threshold and a second one starts;
- two peaks without a dip below the threshold: when the force, after a valley lower than
  ``split_ratio`` times the first peak, rises to more than the valley / ``split_ratio``,
  the first impact ends at the valley and the second starts right after it.

Both halves of such a pair carry ``merged=True``. The block works across batch
boundaries; batches of one sample and of thousands give identical events (the idle scan,
:class:`~app.bounce.baseline.BaselineScan`, is vectorised, but each candidate is confirmed
with an exactly rounded baseline sum, so the result does not depend on where a batch
starts).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from app.bounce.baseline import BaselineScan, signal_rows
from app.bounce.contact import CHUNK, ContactChunk, ContactSums
from app.bounce.events import Impact, ImpactStart
from app.plant import FloatArray, PlatformStates

_IDLE, _CONTACT, _TAIL = 0, 1, 2


@dataclass(frozen=True, slots=True)
class DetectorState:
    """Everything the detector carries from one batch to the next."""

    hist: FloatArray  # (<= baseline_samples + pad, 7): t, F, Mx, My, Fx, Fy (ball's), Mz
    n_clean: int  # trailing samples of ``hist`` that belong to no contact
    phase: int
    last_baseline: tuple[float, ...]  # (6,) used when too few clean samples precede a contact
    acc: ContactSums | None
    warm: bool = False  # a full baseline window has been seen (before it: no detection)
    last_noise: float = 0.0  # force std of the last baseline window, N
    hold: int = 0  # samples left of the hold-off after the last contact's end

    @staticmethod
    def initial() -> DetectorState:
        return DetectorState(np.zeros((0, 7)), 0, _IDLE, (0.0,) * 6, None, False, 0.0, 0)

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
        holdoff: int = 0,
        holdoff_threshold: float = 0.0,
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
        if holdoff < 0 or not (math.isfinite(holdoff_threshold) and holdoff_threshold >= 0.0):
            raise ValueError(
                f"impact detector: holdoff {holdoff} samples, holdoff_threshold "
                f"{holdoff_threshold} N must be >= 0"
            )
        self.holdoff = holdoff
        self.holdoff_threshold = holdoff_threshold
        self.base = BaselineScan(threshold, pad, baseline_samples)
        self.H = self.base.H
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

        Idle, the samples up to the first one over the threshold are scanned at once
        (:class:`~app.bounce.baseline.BaselineScan`); from there on each sample is
        handled as Python floats (:class:`ContactChunk`), and the contact's samples enter the
        history in one push when the step ends (they are not clean, and nothing reads the
        history during a contact)."""
        stop = len(states) if stop is None else min(stop, len(states))
        n = max(stop - start, 0)
        events: list[ImpactStart | Impact] = []
        chunk: ContactChunk | None = None
        j = 0  # next row of ``chunk``
        if state.phase == _IDLE:
            cross = self.base.scan(
                state.hist,
                state.n_clean,
                states,
                start,
                start + n,
                state.last_baseline[0],
                state.warm,
                state.hold,
                self.holdoff_threshold,
            )
            if cross is None:
                return DetectorOutput(self._idle(state, states, start, n), (), n)
            state, chunk, acc = self._begin(state, states, start, n, cross)
            events.append(self._start_event(acc))
            phase, k_contact, k, j = _CONTACT, cross, cross + 1, 1
        else:
            assert state.acc is not None
            acc = dataclasses.replace(state.acc)
            phase, k_contact, k = state.phase, 0, 0
        acc, phase, chunk, k = self._contact(acc, phase, chunk, j, states, start, k, n, events)
        # the contact's samples (the last H of them; from the chunk when it holds them)
        lo, hi = max(start + k_contact, start + k - self.H), start + k
        if chunk is not None and chunk.i0 <= lo:
            rows = chunk.sig[lo - chunk.i0 : hi - chunk.i0]
        else:
            rows = signal_rows(states, lo, hi)
        hist, n_clean = self.base.push(state.hist, state.n_clean, rows, k - k_contact, False)
        acc_out = None if phase == _IDLE else acc
        hold = self.holdoff if phase == _IDLE else 0  # a contact just closed: the hold-off
        new = dataclasses.replace(
            state, hist=hist, n_clean=n_clean, phase=phase, acc=acc_out, hold=hold
        )
        return DetectorOutput(new, tuple(events), k)

    def _idle(
        self, state: DetectorState, states: PlatformStates, start: int, n: int
    ) -> DetectorState:
        """No crossing among the ``n`` samples from ``start``: all of them clean history."""
        rows = signal_rows(states, max(start, start + n - self.H), start + n)
        hist, n_clean = self.base.push(state.hist, state.n_clean, rows, n, clean=True)
        hold = max(state.hold - n, 0)
        return dataclasses.replace(state, hist=hist, n_clean=n_clean, hold=hold)

    def _begin(
        self, state: DetectorState, states: PlatformStates, start: int, n: int, cross: int
    ) -> tuple[DetectorState, ContactChunk, ContactSums]:
        """A contact crosses the threshold at sample ``cross`` (from ``start``): the
        samples before it are clean history (the last H of them kept), its baseline and
        noise are those of the window before it, its first chunk begins at the crossing
        (one signal block for both)."""
        a0 = max(start, start + cross - self.H)
        sig = signal_rows(states, a0, start + min(n, cross + CHUNK))
        base = self.base
        hist, n_clean = base.push(state.hist, state.n_clean, sig[: start + cross - a0], cross, True)
        b = base.mean(hist, n_clean, state.last_baseline)
        noise = base.noise(hist, n_clean, b, state.last_noise)
        onset = min(self.threshold, max(self.onset, self.noise_factor * noise))
        chunk = self._chunk(states, start + cross, start + n, sig[start + cross - a0 :])
        acc = self._open(hist, n_clean, chunk, b, states, merged=False, onset=onset)
        new = dataclasses.replace(
            state, hist=hist, n_clean=n_clean, last_baseline=b, warm=True, last_noise=noise
        )
        return new, chunk, acc

    def _contact(
        self,
        acc: ContactSums,
        phase: int,
        chunk: ContactChunk | None,
        j: int,
        states: PlatformStates,
        start: int,
        k: int,
        n: int,
        events: list[ImpactStart | Impact],
    ) -> tuple[ContactSums, int, ContactChunk | None, int]:
        """The contact state machine over samples ``k..n-1`` (from ``start``; ``j`` the
        next row of ``chunk``): over the threshold (``_CONTACT``), then ``pad`` samples
        below it (``_TAIL``) close the impact, a rise within them starts a merged second
        one; a double peak splits it. Stops at the first event; returns the contact (a
        new one after a split or a merge), the phase (``_IDLE``: closed), the chunk and
        the samples consumed."""
        thr = self.threshold
        while k < n:
            if chunk is None or j == len(chunk.rows):
                chunk, j = self._chunk(states, start + k, start + n), 0
            row = chunk.rows[j]
            f = row[1] - acc.baseline[0]
            k += 1
            j += 1
            if phase == _CONTACT and f > thr:
                split = self._above(acc, row, f, chunk, j - 1)
                if split is not None:
                    first, acc = split
                    events.append(first)
                    events.append(self._start_event(acc))
                    break
                continue
            if phase == _TAIL and f > thr:  # rose again within the padding: a second bounce
                acc.merged = True
                events.append(self._close(acc))
                acc = self._fresh(row, acc.baseline, states, start + k - 1, True, onset=acc.onset)
                self._above(acc, row, f, chunk, j - 1)
                events.append(self._start_event(acc))
                phase = _CONTACT
                break
            self._add(acc, row, f, chunk, j - 1)
            acc.tail = 1 if phase == _CONTACT else acc.tail + 1
            phase = _TAIL
            if acc.tail >= self.pad:
                events.append(self._close(acc))
                phase = _IDLE
                break
        return acc, phase, chunk, k

    def _chunk(
        self, states: PlatformStates, a: int, stop: int, sig: FloatArray | None = None
    ) -> ContactChunk:
        """The next contact samples from batch index ``a`` (at most ``CHUNK``, before
        ``stop``); ``sig``: their signal rows when already built."""
        if sig is None:
            sig = signal_rows(states, a, min(stop, a + CHUNK))
        return ContactChunk.of(states, sig, a, self._off0, self._off1, self._c)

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
    ) -> ContactSums:
        """A contact whose first sample over the threshold is ``row`` (batch index ``i``),
        begun at ``t_on0`` (default: that sample); its start pose moved there."""
        t_i = row[0]
        t0 = t_i if t_on0 is None else t_on0
        pose = states.pose[i] + states.twist[i] * (t0 + self._off0 - t_i)
        return ContactSums(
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
        chunk: ContactChunk,
        b: tuple[float, ...],
        states: PlatformStates,
        merged: bool,
        onset: float,
    ) -> ContactSums:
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
        self,
        acc: ContactSums,
        row: list[float],
        f: float,
        chunk: ContactChunk | None = None,
        j: int = 0,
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
        self, acc: ContactSums, row: list[float], f: float, chunk: ContactChunk, j: int
    ) -> tuple[Impact, ContactSums] | None:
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

    def _split(self, acc: ContactSums) -> tuple[Impact, ContactSums]:
        """A confirmed double peak: the first impact ends at the valley (its sums as they
        were there), the second contact starts right after it with the rest."""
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
        second = ContactSums(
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

    def _close(self, acc: ContactSums) -> Impact:
        """The impact of a finished contact: ``J = h Σ f``, its first moment
        ``h ((t_end - t_first - c) Σ f - Σ f (t - t_first))``, the location
        ``(My, -Mx) / F`` and the force-weighted tilt (module docstring)."""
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

    def _start_event(self, acc: ContactSums) -> ImpactStart:
        """The start of the contact ``acc``."""
        return ImpactStart(
            t_start=acc.t_on0 + self._off0,
            pose=acc.pose_start,
            twist=acc.twist_start,
            baseline=acc.baseline[0],
            merged=acc.merged,
        )
