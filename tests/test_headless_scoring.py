"""Headless scoring: impacts paired with the truth, what the figures leave out, the spread.

The records here are built by hand: ballistic flights of known speed between contacts
of known samples, and detections and estimates placed where the test wants them, so
every count and every error below is known before the scoring runs."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from app.constants import G
from app.headless.run import Record, match_impacts, score, spread, true_contacts

H = 1e-3
V0 = 0.3 * G  # elastic bounces of 0.6 s flights (2 v0 / g)
FLIGHT = 600  # samples from a contact's last sample to the next contact's first
CONTACT = 12  # samples of a contact


def bouncing_record(n_contacts: int, lead: int = 100, tail: int = 200) -> Record:
    """A ball that arrives at ``-V0`` and leaves at ``+V0`` at every contact: the true
    touch is at a contact's first sample, the separation at its last (the flight starts
    there), so the truth of each estimate is ``v_in = -V0``, ``v_out = +V0`` and the next
    flight time ``FLIGHT * H``."""
    period = CONTACT - 1 + FLIGHT
    n = lead + (n_contacts - 1) * period + CONTACT + tail
    t = np.arange(n) * H
    z = np.zeros(n)
    vz = np.zeros(n)
    force = np.zeros(n)
    z[:lead] = V0 * (lead - np.arange(lead)) * H  # the drop, arriving at -V0
    vz[:lead] = -V0
    for i in range(n_contacts):
        k0 = lead + i * period
        k1 = k0 + CONTACT - 1
        force[k0 : k1 + 1] = 1.0
        vz[k0] = -V0
        stop = min(k1 + FLIGHT, n)
        s = (np.arange(k1 + 1, stop) - k1) * H
        z[k1 + 1 : stop] = V0 * s - 0.5 * G * s**2
        vz[k1 + 1 : stop] = V0 - G * s
    zero = np.zeros(n)
    return Record(t, z, zero, vz, force, force, zero, zero)


def estimate(index: int, t_i: float, errors: tuple[float, float, float, float]) -> Any:
    """An estimate whose relative errors (percent) against the bouncing record's truth
    are ``errors`` (v_in, v_out, v_in_pred, dt_pred); NaN: no prediction."""
    a, b, c, d = errors
    return SimpleNamespace(
        index=index,
        t_i=t_i,
        v_i=-V0 * (1 - a / 100),
        v_o=V0 * (1 - b / 100),
        v_i_pred=-V0 * (1 - c / 100),
        dt_pred=FLIGHT * H * (1 - d / 100),
    )


# --- pairing -------------------------------------------------------------------------
def test_match_pairs_one_to_one_within_20_ms() -> None:
    true = [1.0, 2.0, 3.0, 4.0, 5.0]
    det = [1.003, 1.010, 2.019, 3.021, 4.5]
    # 1.010: a second detection of the first contact (taken by the nearer 1.003);
    # 2.019 inside the window, 3.021 outside; 4.5 in mid-flight; nothing near 5.0
    assert match_impacts(true, det) == [0, -1, 1, -1, -1]


def test_match_takes_the_nearest_pairs_first() -> None:
    """Two contacts 15 ms apart and two detections: each detection its nearer contact,
    though the first detection lies within 20 ms of both."""
    assert match_impacts([1.0, 1.015], [1.012, 1.001]) == [1, 0]
    assert match_impacts([1.0, 1.015], [1.012]) == [1]  # the earlier contact: missed
    assert match_impacts([], [1.0]) == [-1]
    assert match_impacts([1.0], []) == []


# --- a hand-built run --------------------------------------------------------------------
def test_score_counts_missed_false_and_each_estimate_left_out() -> None:
    """Six true contacts c0..c5. Detected: c0, c1, c3, c4 (and a second detection 15 ms
    after it), c5 (and one 25 ms after it), and one in mid-flight; c2 is missed. The
    estimates: the drop's (index 0), c1's, the mid-flight detection's, c4's (no
    prediction), c5's (the last, nothing to predict); c3 has none."""
    rec = bouncing_record(6)
    starts = [rec.t[c.k0] for c in true_contacts(rec.force_true)]
    assert len(starts) == 6
    d = [s + 0.002 for s in starts]  # a detection 2 ms after each touch
    mid = starts[3] + 0.3
    detections = [d[0], d[1], d[3], mid, d[4], starts[4] + 0.015, d[5], starts[5] + 0.025]
    rec.estimates = [
        estimate(0, d[0], (9.0, 9.0, 9.0, 9.0)),
        estimate(1, d[1], (0.5, -0.3, 0.2, -0.1)),
        estimate(2, mid, (7.0, 7.0, 7.0, 7.0)),
        estimate(3, d[4], (1.0, 2.0, math.nan, math.nan)),
        estimate(4, d[5], (3.0, -4.0, 5.0, 5.0)),
    ]
    s = score(rec, true_contacts(rec.force_true), detections)
    assert (s.missed, s.false, s.unestimated, s.late) == (1, 3, 1, 0)
    assert s.unscored == {
        "first_bounce": 1,
        "no_true_contact": 1,
        "at_record_edge": 0,
        "ball_at_rest": 0,
        "last_prediction": 1,
        "no_prediction": 1,
    }
    expected = {
        "v_in": [0.5, 1.0, 3.0],
        "v_out": [-0.3, 2.0, -4.0],
        "v_in_pred": [0.2],  # c1's prediction meets c2, whether detected or not
        "dt_pred": [-0.1],
    }
    for key, values in expected.items():
        np.testing.assert_allclose(s.errors[key], values, atol=1e-6, err_msg=key)


def _head(rec: Record, keep: int) -> Record:
    """The record's first ``keep`` samples (a run that ended there)."""
    r = rec
    return Record(
        r.t[:keep],
        r.ball_z[:keep],
        r.ball_x[:keep],
        r.ball_vz[:keep],
        r.force_true[:keep],
        r.force_measured[:keep],
        r.platform_z[:keep],
        r.platform_x[:keep],
    )


def test_a_contact_begun_at_the_record_end_is_late_not_missed() -> None:
    """The last contact begins 10 ms before the record ends: its detection may still come.
    30 ms before the end it had its chance: missed."""
    full = bouncing_record(3)
    k0_last = true_contacts(full.force_true)[-1].k0
    for before_end, late, missed in ((10, 1, 0), (30, 0, 1)):
        rec = _head(full, k0_last + before_end)
        contacts = true_contacts(rec.force_true)
        assert len(contacts) == 3
        first_two = [rec.t[c.k0] + 0.002 for c in contacts[:2]]
        s = score(rec, contacts, first_two)
        assert (s.late, s.missed, s.false) == (late, missed, 0), before_end


def test_a_next_contact_on_the_last_sample_leaves_the_prediction_unscored() -> None:
    """The record ends on the first sample of the next contact: the estimate's own
    velocities are scored, its prediction has no touch to meet (counted, no crash)."""
    full = bouncing_record(3)
    k0_last = true_contacts(full.force_true)[-1].k0
    rec = _head(full, k0_last + 1)
    contacts = true_contacts(rec.force_true)
    assert contacts[-1].k0 == len(rec.t) - 1
    t1 = rec.t[contacts[1].k0] + 0.002
    rec.estimates = [estimate(1, t1, (0.5, 0.6, 0.7, 0.8))]
    s = score(rec, contacts, [t1])
    np.testing.assert_allclose(s.errors["v_in"], [0.5], atol=1e-6)
    np.testing.assert_allclose(s.errors["v_out"], [0.6], atol=1e-6)
    assert len(s.errors["v_in_pred"]) == 0 and s.unscored["at_record_edge"] == 1
    assert (s.missed, s.late) == (1, 1)  # c0 never detected; c2 begun on the last sample


def test_estimates_without_detections_are_their_own_detections() -> None:
    """Scored without a detection list, each estimate stands for its detection: an
    estimate far from every contact is a false impact, not a silent drop."""
    rec = bouncing_record(3)
    starts = [rec.t[c.k0] for c in true_contacts(rec.force_true)]
    rec.estimates = [
        estimate(1, starts[1] + 0.001, (0.4, 0.4, 0.4, 0.4)),
        estimate(2, starts[1] + 0.3, (8.0, 8.0, 8.0, 8.0)),
    ]
    s = score(rec, true_contacts(rec.force_true))
    assert (s.missed, s.false) == (2, 1)
    assert s.unscored["no_true_contact"] == 1
    np.testing.assert_allclose(s.errors["v_in"], [0.4], atol=1e-6)
    np.testing.assert_allclose(s.errors["dt_pred"], [0.4], atol=1e-6)


def test_spread_is_the_percentiles_of_the_magnitudes() -> None:
    x = np.array([-3.0, 1.0, -2.0, 4.0, 0.0])  # |x| = 0 1 2 3 4
    out = spread(x)
    assert out["p50"] == pytest.approx(2.0)
    assert out["p95"] == pytest.approx(3.8)  # linear between 3 and 4 at 0.95 * 4 = 3.8
    assert spread(np.zeros(0)) == {"p50": None, "p95": None}
