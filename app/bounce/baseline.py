"""The force baseline of the impact detector (thesis section 3.4): the history of clean
samples, the baseline window's exact mean and noise, and the idle scan for the first
sample over the threshold. The contact state machine is ``app.bounce.impacts``'.

Sample ``k``'s baseline window ends ``pad`` samples before it and holds the clean
samples (those of no contact) just before that, at most ``baseline_samples`` of them:

.. math:: b_k = \\frac{1}{L_k} \\sum_{i = k - pad - L_k}^{k - pad - 1} F_i, \\qquad
          L_k = \\mathrm{clip}(n_{clean} + k - pad,\\ 0,\\ B)

(thesis: B = 40, pad = 5; an empty window: the last baseline stands in). A contact
begins at the first sample with ``F_k - b_k > threshold``. Means are exactly rounded
(``math.fsum``), so the result does not depend on where a batch starts.
"""

from __future__ import annotations

import math

import numpy as np

from app.plant import FloatArray, PlatformStates

_FEW = 8  # idle scan: candidates confirmed one by one before the means are formed


def _least(a: FloatArray) -> float:
    """The least value of ``a``, NaNs left out (``np.nanmin`` without its all-NaN warning)."""
    return float(np.fmin.reduce(a))


def signal_rows(states: PlatformStates, a: int, b: int) -> FloatArray:
    """Rows ``a..b-1`` of the detector's signal: t, F, Mx, My, Fx, Fy, Mz (the ball's
    force, the negated platform force; the moments as measured)."""
    w = states.wrench[a:b]
    return np.column_stack((states.t[a:b], -w[:, 2], w[:, 3:5], -w[:, 0:2], w[:, 5]))


class BaselineScan:
    """The baseline window over the history of signal rows (module docstring).

    Parameters: ``threshold`` (N), ``pad`` (samples), ``baseline_samples`` (``B``). The
    history ``hist`` holds the last ``H = B + pad`` signal rows, its last ``n_clean``
    of no contact; the caller keeps both (``DetectorState``)."""

    def __init__(self, threshold: float, pad: int, baseline_samples: int) -> None:
        self.threshold = threshold
        self.pad = pad
        self.B = baseline_samples
        self.H = baseline_samples + pad

    # ------------------------------------------------------------------ history
    def push(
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

    def window(self, hist: FloatArray, n_clean: int) -> FloatArray:
        """The baseline window: the clean samples (up to ``baseline_samples``) just before
        the padded start (possibly none)."""
        L = max(min(n_clean - self.pad, self.B), 0)
        e = len(hist) - self.pad
        return hist[e - L : e]

    def mean(self, hist: FloatArray, n_clean: int, last_b: tuple[float, ...]) -> tuple[float, ...]:
        """Exact mean of the baseline window, per signal column; ``last_b`` when it is empty."""
        seg = self.window(hist, n_clean)
        L = len(seg)
        if L == 0:
            return last_b
        return tuple(math.fsum(col) / L for col in seg[:, 1:7].T.tolist())

    def noise(self, hist: FloatArray, n_clean: int, b: tuple[float, ...], last: float) -> float:
        """Standard deviation of the force over the baseline window (about its mean
        ``b[0]``); ``last`` with fewer than two samples in it."""
        seg = self.window(hist, n_clean)
        if len(seg) <= 1:
            return last
        d = seg[:, 1] - b[0]
        return math.sqrt(math.fsum((d * d).tolist()) / len(seg))

    # ------------------------------------------------------------------ idle scan
    def scan(
        self,
        hist: FloatArray,
        n_clean: int,
        states: PlatformStates,
        start: int,
        stop: int,
        last_b: float,
        warm: bool,
        hold: int = 0,
        hold_threshold: float = 0.0,
    ) -> int | None:
        """Index (from ``start``) of the first sample of ``states`` before ``stop`` over the
        threshold, or None. Until the first full baseline window (``warm``) no contact is
        detected: the force offset is unknown (a robot's model error can be several newtons).

        ``L_k`` is none at first (the last baseline stands in), then grows from the first
        clean sample on, full from ``k_full`` on. Candidates first by a bound: every
        window is a mean of clean samples (or the last baseline), none below the least of
        them ``lo``, so only a force over ``lo + threshold`` can cross; a flat flight
        force leaves the contact's samples alone. When more pass (a noisy or drifting
        force), the candidates are those over each sample's own mean
        (:meth:`_over_means`). Each candidate is confirmed with an exactly rounded sum."""
        m = max(stop - start, 0)
        if m == 0:
            return None
        H, pad, B = len(hist), self.pad, self.B
        force = -states.wrench[start:stop, 2]
        full = np.concatenate((hist[:, 1], force))  # the force: history, then the new samples
        k_pos = min(max(pad - n_clean + 1, 0), m)  # first sample with a window (L > 0)
        k_full = min(max(B + pad - n_clean, k_pos), m)  # first sample with a full window
        k0 = 0 if warm else k_full  # before warm: only samples with a full window
        if k0 >= m:
            return None
        # the bound (NaN samples left out: no sample crosses over them), lowered by far
        # more than the exact means' rounding (a few ulps)
        lo = _least(full[H - n_clean :])
        if k_pos > 0:
            lo = min(lo, last_b)
        lo -= 1e-9 * (1.0 + abs(lo))
        cand = (k0 + (force[k0:] - lo > self.threshold).nonzero()[0]).tolist()
        thr_hold = max(self.threshold, hold_threshold)
        for jj in cand[:_FEW]:
            if self._crosses(full, H, n_clean, jj, last_b, thr_hold if jj < hold else None):
                return jj
        if len(cand) <= _FEW:
            return None
        # many false candidates (a noisy or drifting force): those over their own means
        k1 = cand[_FEW]
        over = self._over_means(full, H, n_clean, m, k_pos, k_full, last_b)
        for jj in (k1 + over[k1:].nonzero()[0]).tolist():
            if self._crosses(full, H, n_clean, jj, last_b, thr_hold if jj < hold else None):
                return jj
        return None

    def _crosses(
        self,
        full: FloatArray,
        H: int,
        n_clean: int,
        k: int,
        last_b: float,
        threshold: float | None = None,
    ) -> bool:
        """Whether new sample ``k`` (``full[H + k]``) exceeds the exactly rounded mean of its
        baseline window (:meth:`scan`) by more than the threshold (``threshold``: this
        sample's own, default the scan's)."""
        L = min(max(n_clean + k - self.pad, 0), self.B)
        if L > 0:
            e = H + k - self.pad
            b = math.fsum(full[e - L : e].tolist()) / L
        else:
            b = last_b
        return float(full[H + k]) - b > (self.threshold if threshold is None else threshold)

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
        of the crossings, see :meth:`scan`)."""
        pad, B = self.pad, self.B
        c = np.concatenate(([0.0], np.cumsum(full)))  # c[i]: the sum of full[:i]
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
