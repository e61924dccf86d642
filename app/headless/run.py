"""Headless runs: one scenario through the station loop, scored against simulated truth.

Scoring follows the thesis (section 3.8.2, eqs. 3.16-3.17): relative error = (ground truth
- estimate) / ground truth x 100 %, for the incoming velocity ``v_in`` (backward estimate),
the outgoing velocity ``v_out`` (forward estimate), the predicted incoming velocity
``v_in_pred`` and the predicted flight time ``dt_pred`` of the next bounce. The first
bounce's estimates (no trajectory was prescribed) and each run's last prediction (no next
bounce to compare with) are discarded, as in the thesis.

Ground truth is taken at the true instants of touch and separation, which fall between
1 ms samples: from the last free sample before a contact the ball's gap to the platform
closes at the relative speed, so ``t_touch = t_free + gap / |v_rel|`` and the incoming
velocity is the free flight's there, ``v_in = v_free - g (t_touch - t_free)``; likewise
backwards from the first free sample after the contact for ``t_sep`` and ``v_out``. The
flight time is ``t_touch[i+1] - t_sep[i]``. So the figures do not depend on which sample
an estimator calls the start or end of a contact.

Detections and true contacts are paired one to one (:func:`match_impacts`): a detection
whose start lies within :data:`MATCH_WINDOW` of a true contact's first sample is that
contact's, the nearest pairs first. A true contact left without a detection is a missed
impact, a detection left without a true contact a false one; each estimate is scored
against the contact its own detection was paired with. Whatever the figures leave out is
counted: missed and false impacts, detected contacts without an estimate, and the
estimates left unscored, by reason.

The spread: besides the signed medians (the bias, as the thesis reports it) each estimate's
|relative error| at the 50th and 95th percentile, and the settled apexes' |error| at the
95th. A run is *tracking* when it is sustained and its last five apexes are within +-5 %.
"""

from __future__ import annotations

import itertools
import math
import time
from bisect import bisect_left
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from app.bounce.bouncer import BounceEstimate
from app.bounce.impacts import ImpactStart
from app.constants import G
from app.headless.scenarios import Scenario
from app.plant import FloatArray, Plant, PlatformStates, SampleBatch
from app.station.loop import LoopTick, build_loop


@dataclass(frozen=True, slots=True)
class Contact:
    """One true contact, from the simulator's contact force (samples k0..k1 inclusive)."""

    k0: int
    k1: int


@dataclass(slots=True)
class Record:
    """What a run keeps: per-sample truth and the controller's estimates."""

    t: FloatArray
    ball_z: FloatArray
    ball_x: FloatArray
    ball_vz: FloatArray
    force_true: FloatArray
    force_measured: FloatArray
    platform_z: FloatArray
    platform_x: FloatArray
    ball_y: FloatArray = field(default_factory=lambda: np.zeros(0))
    estimates: list[BounceEstimate] = field(default_factory=list)
    fault_counts: dict[str, int] = field(default_factory=dict)
    detections: list[float] = field(default_factory=list)
    """Start times of the detected impacts (each :class:`ImpactStart`, in order)."""


@dataclass(slots=True)
class RunResult:
    summary: dict[str, Any]
    record: Record
    errors: dict[str, FloatArray]
    """Per-bounce relative errors (percent) after the thesis's discards."""
    apex_errors: FloatArray = field(default_factory=lambda: np.zeros(0))
    """Relative errors (percent) of the settled apexes (the first within the band and
    every later one; none if the run never settled)."""


def true_contacts(force: FloatArray) -> list[Contact]:
    """Runs of samples with a positive true contact force."""
    on = np.zeros(len(force) + 2, dtype=bool)  # padded with a free sample at either end
    np.greater(force, 0.0, out=on[1:-1])
    # the state changes at a contact's first sample and after its last, alternately
    changes = np.flatnonzero(on[1:] != on[:-1]).tolist()
    return [Contact(a, b - 1) for a, b in zip(changes[::2], changes[1::2], strict=True)]


def apexes(rec: Record, contacts: list[Contact]) -> tuple[FloatArray, FloatArray]:
    """Apex times and heights of every complete flight after the first contact."""
    ts, hs = [], []
    for a, b in itertools.pairwise(contacts):
        seg = slice(a.k1 + 1, b.k0)
        if seg.stop - seg.start < 3:
            continue
        k = seg.start + int(np.argmax(rec.ball_z[seg]))
        ts.append(rec.t[k])
        hs.append(rec.ball_z[k])
    if contacts:  # the flight in progress at the end counts once its apex has passed
        tail = slice(contacts[-1].k1 + 1, len(rec.t))
        if tail.stop - tail.start > 3:
            z = rec.ball_z[tail]
            k = tail.start + int(np.argmax(z))
            if z.max() > max(z[0], z[-1]) + 1e-3:  # rose and is falling again
                ts.append(rec.t[k])
                hs.append(rec.ball_z[k])
    return np.asarray(ts), np.asarray(hs)


def settle_index(heights: FloatArray, reference: float, band_pct: float) -> int | None:
    """Settling: the first apex within +-band of the reference (None if none is). The
    apex figures "after settling" are taken over it and every later apex: on a noisy
    plant single apexes scatter by a few percent, and a figure over only the tail that
    never again left the band would pick its apexes by their error."""
    inside = np.abs(heights - reference) <= band_pct / 100.0 * reference
    return int(np.argmax(inside)) if inside.any() else None


def _touch(rec: Record, k: int, direction: int) -> tuple[float, float]:
    """(time, ball velocity) of the true touch (direction -1, ``k`` the contact's first
    sample) or separation (+1, ``k`` its last sample).

    A sample's contact force may be the mean over the tick after its state (the lumped
    plants, the hexapod), so the state at a contact's first sample can still be free:
    the free state next to the contact is whichever of ``k`` and its neighbour outside
    the contact still has the ball clear of the platform.
    """
    t, z, zp = rec.t.item, rec.ball_z.item, rec.platform_z.item  # samples as floats
    out = k - 1 if direction < 0 else k + 1
    clear = z(k) - zp(k) >= 0.0
    free = k if direction < 0 and clear else out
    if direction > 0 and clear and k + 1 < len(rec.t):
        free = k + 1
    nb = free + 1 if direction < 0 else free - 1  # the neighbour towards the contact
    t_free, t_nb, zp_free, v_free = t(free), t(nb), zp(free), rec.ball_vz.item(free)
    v_plate = (zp(nb) - zp_free) / (t_nb - t_free)
    gap = max(z(free) - zp_free, 0.0)
    v_rel = abs(v_free - v_plate)
    h = abs(t_nb - t_free)
    dt = min(gap / v_rel, h) if v_rel > 1e-9 else 0.0
    if direction < 0:
        return t_free + dt, v_free - G * dt
    return t_free - dt, v_free + G * dt


MATCH_WINDOW = 0.02
"""A detection and a true contact are one impact when their starts lie within 20 ms: a
detection starts within a few ms of the touch, a contact lasts 10-20 ms and a flight
more than 0.1 s."""

ERROR_KEYS = ("v_in", "v_out", "v_in_pred", "dt_pred")


def match_impacts(
    true_starts: Sequence[float], detections: Sequence[float], window: float = MATCH_WINDOW
) -> list[int]:
    """For each detection, the index of its true contact, or -1 (a false impact).

    One to one: a true contact is paired with at most one detection, the pairs with the
    nearest starts first (of two as near, the earlier detection, then the earlier
    contact), and only pairs within ``window``. ``true_starts`` increases."""
    pairs: list[tuple[float, int, int]] = []
    n = len(true_starts)
    for i, t in enumerate(detections):
        j = bisect_left(true_starts, t - window)
        while j < n and true_starts[j] <= t + window:
            d = abs(true_starts[j] - t)
            if d <= window:
                pairs.append((d, i, j))
            j += 1
    pairs.sort()
    of = [-1] * len(detections)
    taken = [False] * n
    for _, i, j in pairs:
        if of[i] < 0 and not taken[j]:
            of[i], taken[j] = j, True
    return of


@dataclass(frozen=True, slots=True)
class Scores:
    """A run's estimates against the truth, and what was left out of the figures."""

    errors: dict[str, FloatArray]
    """Per-bounce relative errors (percent) of each estimate (:data:`ERROR_KEYS`)."""
    missed: int
    """True contacts that no detection was paired with."""
    false: int
    """Detections paired with no true contact."""
    unestimated: int
    """True contacts detected, but without an estimate (the controller was not bouncing)."""
    late: int
    """True contacts begun within :data:`MATCH_WINDOW` of the record's end and not detected
    by then: neither missed nor detected yet."""
    unscored: dict[str, int]
    """Estimates (or their predictions) left unscored, by reason."""


def score(
    rec: Record, contacts: list[Contact], detections: Sequence[float] | None = None
) -> Scores:
    """Relative errors (percent) of each estimate against the truth, thesis discards
    applied, and the counts of what they leave out. ``detections``: the detected impacts'
    start times (default: those of the estimates, one detection each)."""
    out: dict[str, list[float]] = {k: [] for k in ERROR_KEYS}
    unscored = dict.fromkeys(
        (
            "first_bounce",
            "no_true_contact",
            "at_record_edge",
            "ball_at_rest",
            "last_prediction",
            "no_prediction",
        ),
        0,
    )
    det = [e.t_i for e in rec.estimates] if detections is None else list(detections)
    starts: list[float] = [rec.t.item(c.k0) for c in contacts]
    paired = match_impacts(starts, det)
    contact_of = dict(zip(det, paired, strict=True))  # an estimate's t_i is its detection's
    estimated: set[int] = set()
    n = len(rec.t)
    for est in rec.estimates:
        j = contact_of.get(est.t_i, -1)
        if j >= 0:
            estimated.add(j)
        if est.index == 0:
            unscored["first_bounce"] += 1  # altered backward estimate, no trajectory (3.8.2)
            continue
        if j < 0:
            unscored["no_true_contact"] += 1
            continue
        reason = _score_one(rec, contacts, j, est, out, n)
        if reason is not None:
            unscored[reason] += 1
    detected = {j for j in paired if j >= 0}
    t_last = rec.t.item(n - 1) if n else 0.0
    undetected = [j for j in range(len(contacts)) if j not in detected]
    late = sum(1 for j in undetected if starts[j] > t_last - MATCH_WINDOW)
    return Scores(
        errors={k: np.asarray(v) for k, v in out.items()},
        missed=len(undetected) - late,
        false=paired.count(-1),
        unestimated=len(detected - estimated),
        late=late,
        unscored=unscored,
    )


def _score_one(
    rec: Record,
    contacts: list[Contact],
    j: int,
    est: BounceEstimate,
    out: dict[str, list[float]],
    n: int,
) -> str | None:
    """Append one estimate's errors against contact ``j``; the reason if (part of) it is
    left unscored."""
    c = contacts[j]
    if c.k0 == 0 or c.k1 + 2 >= n:
        return "at_record_edge"
    _t_in, v_in_gt = _touch(rec, c.k0, -1)
    t_sep, v_out_gt = _touch(rec, c.k1, +1)
    if v_in_gt == 0.0 or v_out_gt == 0.0:
        return "ball_at_rest"  # on the platform: no relative error to take
    out["v_in"].append(100.0 * (v_in_gt - est.v_i) / v_in_gt)
    out["v_out"].append(100.0 * (v_out_gt - est.v_o) / v_out_gt)
    if j + 1 == len(contacts):
        return "last_prediction"  # nothing to meet
    if not (math.isfinite(est.v_i_pred) and math.isfinite(est.dt_pred)):
        return "no_prediction"  # a merged or lost bounce
    nxt = contacts[j + 1]
    if nxt.k0 + 1 >= n:
        return "at_record_edge"  # the next touch on the last sample: its flight is cut off
    t_next, v_pred_gt = _touch(rec, nxt.k0, -1)
    dt_gt = t_next - t_sep
    if v_pred_gt == 0.0 or dt_gt == 0.0:
        return "ball_at_rest"
    out["v_in_pred"].append(100.0 * (v_pred_gt - est.v_i_pred) / v_pred_gt)
    out["dt_pred"].append(100.0 * (dt_gt - est.dt_pred) / dt_gt)
    return None


def estimate_errors(rec: Record, contacts: list[Contact]) -> dict[str, FloatArray]:
    """Relative errors (percent) of each estimate against the truth, thesis discards applied."""
    return score(rec, contacts).errors


def spread(x: FloatArray) -> dict[str, float | None]:
    """The 50th and 95th percentiles of |x| (None for no values)."""
    if not len(x):
        return {"p50": None, "p95": None}
    p50, p95 = np.percentile(np.abs(x), [50.0, 95.0])
    return {"p50": float(p50), "p95": float(p95)}


INTERMEDIATE_MM = 25.0
"""A landing further than this from its wanted point is an intermediate bounce: a quarter
of the 100 mm between the thesis's alternating points (section 4.x, figure 4.7)."""


def landing_errors(rec: Record, contacts: list[Contact]) -> tuple[FloatArray, FloatArray]:
    """Per contact from the third on: (true landing point (n, 2), error to the point the
    previous bounce aimed at (n,), mm). The landing point is the ball centre's (x, y) at
    the first sample of contact."""
    if not rec.estimates or len(rec.ball_y) != len(rec.t):
        return np.zeros((0, 2)), np.zeros(0)
    est_t = np.array([e.t_i for e in rec.estimates])
    points, errs = [], []
    for j, c in enumerate(contacts):
        if j < 2:
            continue  # the drop and the first controlled flight: no aimed landing yet
        prev = contacts[j - 1]
        i = int(np.argmin(np.abs(est_t - rec.t[prev.k0])))
        if abs(est_t[i] - rec.t[prev.k0]) > 0.02:
            continue
        aim = np.asarray(rec.estimates[i].target)
        xy = np.array([rec.ball_x[c.k0], rec.ball_y[c.k0]])
        points.append(xy)
        errs.append(1e3 * float(np.linalg.norm(xy - aim)))
    return np.asarray(points).reshape(-1, 2), np.asarray(errs)


def _gain(loop: Any) -> float | None:
    cal = loop.calibration
    return None if cal is None or cal.estimate is None else float(cal.estimate.gain)


def _median(x: FloatArray) -> float | None:
    return float(np.median(x)) if len(x) else None


def _append(parts: dict[str, list[FloatArray]], batch: SampleBatch, states: PlatformStates) -> None:
    tr = batch.truth
    parts["t"].append(batch.t)
    parts["force_measured"].append(states.wrench[:, 2])  # negated once joined
    if tr is not None:
        parts["ball_z"].append(tr.ball_pos[:, 2])
        parts["ball_x"].append(tr.ball_pos[:, 0])
        parts["ball_y"].append(tr.ball_pos[:, 1])
        parts["ball_vz"].append(tr.ball_vel[:, 2])
        parts["force_true"].append(tr.contact_force)
        parts["platform_z"].append(tr.platform_pose[:, 2])
        parts["platform_x"].append(tr.platform_pose[:, 0])


def _joined(parts: dict[str, list[FloatArray]], t_end: float) -> dict[str, FloatArray]:
    """Each record's parts joined, up to the last sample at or before ``t_end`` (the plant
    may have computed past the run's end; sample times increase, so the samples kept are
    the first ones); the measured force negated into the ball's push, as sensed."""
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in parts.items()}
    n = len(cat["t"])
    keep = int(cat["t"].searchsorted(t_end, side="right"))
    cat = {k: v[:keep] if len(v) == n else v for k, v in cat.items()}
    np.negative(cat["force_measured"], out=cat["force_measured"])  # (its own joined copy)
    return cat


def run_scenario(
    scenario: Scenario,
    progress: Any = None,
    plant: Plant | None = None,
    on_tick: Callable[[LoopTick], None] | None = None,
) -> RunResult:
    """Run one bouncing scenario headless (lookahead plant) and score it.

    ``progress``: optional callable ``progress(sim_time, duration)``. ``plant``: a
    lookahead plant built from the same plant parameters, reused (it is reset first and
    left open for the caller); a sweep's cases that differ only in the run and controller
    parameters share one. ``on_tick``: called with every loop tick that brought samples
    (a recorder's :meth:`~app.recording.recorder.Recorder.tick`).
    """
    if scenario.kind == "weights":
        raise ValueError("the weights scenario is run by run_weights, not run_scenario")
    rs = scenario.run
    loop = build_loop(
        scenario.plant, scenario.plant_params, scenario.controller, lookahead=True, plant=plant
    )
    loop.set_reference(rs.reference_height)
    loop.arm(rs.drop_height)
    if not loop.plant.drop_ball(rs.drop_height, rs.drop_x, rs.drop_y):
        raise RuntimeError(f"plant {scenario.plant} cannot drop a ball")
    keys = ("t", "ball_z", "ball_x", "ball_vz", "force_true", "force_measured")
    parts: dict[str, list[FloatArray]] = {
        k: [] for k in (*keys, "platform_z", "platform_x", "ball_y")
    }
    estimates: list[BounceEstimate] = []
    detections: list[float] = []
    fault_counts: dict[str, int] = {}
    wall0 = time.perf_counter()
    empty_reads = 0
    while loop.t < rs.duration:
        tick = loop.step()
        if len(tick.batch) == 0:
            empty_reads += 1
            if empty_reads > 100:
                raise RuntimeError(f"plant {scenario.plant} returned no samples")
            continue
        _append(parts, tick.batch, tick.states)
        if on_tick is not None:
            on_tick(tick)
        for ev in tick.events:
            if isinstance(ev, BounceEstimate):
                estimates.append(ev)
            elif isinstance(ev, ImpactStart):
                detections.append(ev.t_start)
        for f in tick.faults:
            fault_counts[f.code] = fault_counts.get(f.code, 0) + 1
        if progress is not None:
            progress(loop.t, rs.duration)
    wall = time.perf_counter() - wall0
    if plant is None:
        loop.plant.close()
    t_end = rs.duration + 1e-9
    rec = Record(
        **_joined(parts, t_end),
        estimates=[e for e in estimates if e.t_i <= t_end],  # as the samples: to the end
        fault_counts=fault_counts,
        detections=[t for t in detections if t <= t_end],
    )
    return summarize(scenario, rec, wall, _gain(loop))


def _sideways(rec: Record, contacts: list[Contact], mode: str) -> dict[str, Any]:
    """2D/3D: the landings against their aimed points."""
    if mode == "1d":
        return {}
    pts, lerr = landing_errors(rec, contacts)
    return {
        "mode": mode,
        "landing_error_median_mm": _median(lerr),
        "intermediate_bounces": int(np.sum(lerr > INTERMEDIATE_MM)),
        "landings": [[round(float(x), 5), round(float(y), 5)] for x, y in pts],
        "landing_errors_mm": [round(float(e), 2) for e in lerr],
        "tilt_clipped_bounces": sum(1 for e in rec.estimates if e.tilt_clipped),
    }


def summarize(
    scenario: Scenario, rec: Record, wall: float = 0.0, gain: float | None = None
) -> RunResult:
    """A run's record scored against its truth: the summary (the run JSON) and the
    per-bounce errors behind it. ``wall``: the run's wall time (s); ``gain``: the
    calibrated impulse gain."""
    rs = scenario.run
    contacts = true_contacts(rec.force_true)
    apex_t, apex_h = apexes(rec, contacts)
    ref = rs.reference_height
    settle = settle_index(apex_h, ref, rs.settle_band)
    rel = 100.0 * (apex_h - ref) / ref
    after = rel[settle:] if settle is not None else rel[min(3, len(rel)) :]
    settled = rel[settle:] if settle is not None else rel[:0]
    scores = score(rec, contacts, rec.detections)
    errors = scores.errors
    last_contact_t = rec.t[contacts[-1].k1] if contacts else 0.0
    sustained = bool(
        len(contacts) >= 10
        and rs.duration - last_contact_t < 2.0
        and len(apex_h) >= 3
        and np.all(apex_h[-3:] >= 0.25 * ref)
    )
    last5 = bool(len(rel) >= 5 and np.all(np.abs(rel[-5:]) <= 5.0))
    steps = len(rec.t)
    summary: dict[str, Any] = {
        "scenario": scenario.name,
        "plant": scenario.plant,
        "parameters": {**rs.model_dump(), **scenario.plant_params, **scenario.controller},
        "bounces": len(contacts),
        "sustained": sustained,
        "tracking": sustained and last5,
        "reference_height": ref,
        "apexes": [round(h, 5) for h in apex_h.tolist()],
        "apex_times": [round(x, 4) for x in apex_t.tolist()],
        "apex_rel_error_median": _median(after),
        "apex_abs_error_p95": spread(settled)["p95"],
        "settled": settle is not None,
        "settle_bounces": settle,
        "settled_apexes": len(settled),
        "apex_within_band_after_settling": (
            float(np.mean(np.abs(after) <= rs.settle_band)) if len(after) else None
        ),
        "last5_within_5pct": last5,
        "rel_error_median": {k: _median(v) for k, v in errors.items()},
        "abs_rel_error": {k: {**spread(v), "bounces": len(v)} for k, v in errors.items()},
        "evaluated_bounces": {k: len(v) for k, v in errors.items()},
        "detected_impacts": len(rec.detections),
        "missed_impacts": scores.missed,
        "false_impacts": scores.false,
        "unestimated_impacts": scores.unestimated,
        "late_contacts": scores.late,
        "unscored_estimates": scores.unscored,
        "saturated_bounces": sum(1 for e in rec.estimates if e.saturated),
        "faults": rec.fault_counts,
        "impulse_gain_estimate": gain,
        "sim_seconds": float(rec.t[-1]) if steps else 0.0,
        "steps": steps,
        "wall_seconds": wall,
        "steps_per_second": steps / wall if wall > 0 else None,
        "realtime_factor": (float(rec.t[-1]) / wall) if wall > 0 and steps else None,
        **_sideways(rec, contacts, str(scenario.controller.get("mode", "1d"))),
    }
    return RunResult(summary, rec, errors, settled)
