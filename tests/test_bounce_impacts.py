"""Impact detector: timing and impulse against the numpy plant, baseline removal, merged
bounces, location from the moments, batch-size invariance; the baseline scan alone."""

from __future__ import annotations

import itertools
import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.bounce.baseline import BaselineScan, signal_rows
from app.bounce.impacts import DetectorState, Impact, ImpactDetector, ImpactStart
from app.constants import G
from app.plant import FloatArray, PlatformStates
from tests.support.bounce_sim import BallPlant, free_parabola, true_contacts

H = 1e-3


def states_from_force(
    f: FloatArray, x: float = 0.0, y: float = 0.0, t0: float = 0.0
) -> PlatformStates:
    n = len(f)
    t = t0 + H * np.arange(1, n + 1, dtype=np.float64)
    w = np.zeros((n, 6))
    w[:, 2] = -f
    w[:, 3] = -y * f  # Mx = y Fz
    w[:, 4] = x * f  # My = -x Fz
    pose = np.zeros((n, 6))
    pose[:, 2] = 0.001 * np.sin(t)
    twist = np.zeros((n, 6))
    twist[:, 2] = 0.001 * np.cos(t)
    return PlatformStates(t, pose, twist, w)


def pulse(n: int, k0: int, width: int, peak: float) -> FloatArray:
    f = np.zeros(n)
    k = np.arange(width)
    f[k0 : k0 + width] = peak * np.sin(math.pi * (k + 0.5) / width)
    return f


def run(det: ImpactDetector, s: PlatformStates, cuts: list[int]) -> list[Any]:
    """Feed ``s`` in pieces (cut positions); re-feed what an Impact left unconsumed."""
    state = DetectorState.initial()
    events: list[Any] = []
    bounds = [0, *sorted(c for c in cuts if 0 < c < len(s)), len(s)]
    for a, b in itertools.pairwise(bounds):
        pos = a
        while pos < b:
            out = det.step(state, s, pos, b)
            state = out.state
            events.extend(out.events)
            pos += out.consumed
    return events


def key(ev: Any) -> tuple[Any, ...]:
    vals = []
    for name in ev.__dataclass_fields__:
        v = getattr(ev, name)
        vals.append(tuple(v.tolist()) if isinstance(v, np.ndarray) else v)
    return (type(ev).__name__, *vals)


def test_single_impact_against_plant() -> None:
    plant = BallPlant(k_c=3000.0, d_c=3.0)
    plant.drop(1.0)
    smp = plant.run(700)
    det = ImpactDetector(1.0, 5, 40, H)
    evs = run(det, smp.states(), [])
    starts = [e for e in evs if isinstance(e, ImpactStart)]
    imps = [e for e in evs if isinstance(e, Impact)]
    assert len(starts) == 1 and len(imps) == 1
    imp = imps[0]
    (a, b), *_ = true_contacts(smp.force)
    # the momentum the contact gave: m Δv + m g T (gravity acts during the contact),
    # from the free flights before and after it
    _, v_in = free_parabola(smp.t[a - 40 : a], smp.ball_z[a - 40 : a], imp.t_start)
    _, v_out = free_parabola(smp.t[b + 1 : b + 41], smp.ball_z[b + 1 : b + 41], imp.t_end)
    j_true = 0.057 * (v_out - v_in) + 0.057 * G * imp.duration
    assert imp.impulse == pytest.approx(j_true, rel=1e-9)
    # the contact began within the tick before its first sample and ended in the tick
    # after its last one; the detector takes the middle of each
    assert imp.t_start == pytest.approx(smp.t[a] - 0.5 * H)
    assert imp.t_end == pytest.approx(smp.t[b] + 0.5 * H)
    gap = smp.ball_z - smp.pose[:, 2]
    assert gap[a - 1] > 0 > gap[a]
    assert imp.peak == pytest.approx(smp.force.max())
    assert not imp.merged and starts[0].t_start == imp.t_start


def test_impact_start_is_emitted_at_the_threshold_crossing() -> None:
    f = pulse(200, 100, 15, 20.0)
    s = states_from_force(f)
    det = ImpactDetector(1.0, 5, 40, H)
    state = DetectorState.initial()
    k_first = int(np.flatnonzero(f > 1.0)[0])
    for k in range(len(f)):
        out = det.step(state, s, k, k + 1)
        state = out.state
        if any(isinstance(e, ImpactStart) for e in out.events):
            assert k == k_first
            break
    else:
        pytest.fail("no ImpactStart")


def test_baseline_is_removed() -> None:
    """A constant offset plus a slow drift (the robot's model error) leaves the impulse
    as it was; summing the raw force would not."""
    n = 400
    clean = pulse(n, 200, 18, 27.0)
    t = H * np.arange(n)
    rng = np.random.default_rng(3)
    dirty = clean + 3.0 + 0.5 * t + 0.01 * rng.standard_normal(n)
    det = ImpactDetector(1.0, 5, 40, H)
    a = [e for e in run(det, states_from_force(clean), []) if isinstance(e, Impact)]
    b = [e for e in run(det, states_from_force(dirty), []) if isinstance(e, Impact)]
    assert len(a) == len(b) == 1
    assert b[0].impulse == pytest.approx(a[0].impulse, rel=0.01)
    assert b[0].baseline == pytest.approx(3.0 + 0.5 * t[200 - 5 - 20], abs=0.02)
    raw = H * dirty[195:223].sum()
    assert abs(raw - a[0].impulse) > 0.1 * a[0].impulse


@pytest.mark.parametrize("gap", [1, 3])
def test_merged_bounces_with_a_dip(gap: int) -> None:
    """The force drops below the threshold for fewer samples than the padding and rises
    again: two impacts, both flagged, impulses not summed."""
    f = pulse(300, 100, 12, 15.0) + pulse(300, 112 + gap, 10, 8.0)
    det = ImpactDetector(1.0, 5, 40, H)
    evs = run(det, states_from_force(f), [])
    imps = [e for e in evs if isinstance(e, Impact)]
    assert len(imps) == 2 and all(i.merged for i in imps)
    assert [isinstance(e, ImpactStart) for e in evs].count(True) == 2
    j1, j2 = H * pulse(300, 100, 12, 15.0).sum(), H * pulse(300, 112 + gap, 10, 8.0).sum()
    assert imps[0].impulse == pytest.approx(j1, rel=0.02)
    assert imps[1].impulse == pytest.approx(j2, rel=0.02)
    assert imps[0].t_end <= imps[1].t_start


def test_merged_bounces_with_two_peaks() -> None:
    """Two overlapping contacts: the force never drops below the threshold, but the valley
    between the peaks splits them."""
    p1, p2 = pulse(300, 100, 12, 20.0), pulse(300, 110, 14, 15.0)
    f = p1 + p2
    assert f[100:124].min() > 1.0  # never below the threshold in between
    det = ImpactDetector(1.0, 5, 40, H)
    evs = run(det, states_from_force(f), [])
    imps = [e for e in evs if isinstance(e, Impact)]
    assert len(imps) == 2 and all(i.merged for i in imps)
    assert imps[0].impulse + imps[1].impulse == pytest.approx(H * f.sum(), rel=1e-9)
    assert imps[0].peak == pytest.approx(f[100:110].max())
    assert imps[1].peak > 0.8 * 15.0
    assert imps[0].t_end == pytest.approx(imps[1].t_start)


def test_separate_bounces_are_not_merged() -> None:
    f = pulse(400, 100, 12, 15.0) + pulse(400, 200, 12, 15.0)
    evs = run(ImpactDetector(1.0, 5, 40, H), states_from_force(f), [])
    imps = [e for e in evs if isinstance(e, Impact)]
    assert len(imps) == 2 and not any(i.merged for i in imps)


def test_single_peak_is_never_split() -> None:
    """A lumped-plant contact (one peak, a damper step at the start) stays one impact."""
    plant = BallPlant(k_c=5000.0, d_c=4.0)
    plant.drop(0.3)
    smp = plant.run(2500)  # several passive bounces, lower each time
    evs = run(ImpactDetector(1.0, 5, 40, H), smp.states(), [])
    imps = [e for e in evs if isinstance(e, Impact)]
    assert len(imps) == len(true_contacts(smp.force)) >= 4
    assert not any(i.merged for i in imps)


def test_location_from_moments() -> None:
    f = pulse(300, 100, 15, 20.0)
    evs = run(ImpactDetector(1.0, 5, 40, H), states_from_force(f, x=0.03, y=-0.02), [])
    imp = next(e for e in evs if isinstance(e, Impact))
    assert imp.location == pytest.approx((0.03, -0.02))


def _long_signal() -> FloatArray:
    rng = np.random.default_rng(7)
    n = 1500
    f = 0.5 + 0.01 * rng.standard_normal(n)
    f += pulse(n, 100, 15, 25.0)  # a plain impact
    f += pulse(n, 400, 12, 15.0) + pulse(n, 414, 10, 8.0)  # merged, with a dip
    f += pulse(n, 800, 12, 20.0) + pulse(n, 810, 14, 15.0)  # merged, two peaks
    f += pulse(n, 1200, 15, 25.0)
    return f


@settings(max_examples=40, deadline=None)
@given(cuts=st.lists(st.integers(1, 1499), max_size=30))
def test_batch_size_invariance(cuts: list[int]) -> None:
    s = states_from_force(_long_signal(), x=0.01)
    det = ImpactDetector(1.0, 5, 40, H)
    ref = [key(e) for e in run(det, s, list(range(1, 1500)))]  # one sample at a time
    assert len([k for k in ref if k[0] == "Impact"]) == 6
    assert [key(e) for e in run(det, s, cuts)] == ref


def test_long_contact_at_once_in_pieces_and_sample_by_sample() -> None:
    """A contact far longer than the padding (the ball pressed on the platform for 0.1 s)
    and a plain one after it: the same events whether the samples come in one batch, in
    odd pieces (cuts inside the contact) or one at a time; the impulse is the padded sum."""
    n = 600
    long = pulse(n, 100, 100, 12.0)
    f = long + pulse(n, 300, 15, 20.0)
    s = states_from_force(f, x=0.01)
    det = ImpactDetector(1.0, 5, 40, H)
    ref = [key(e) for e in run(det, s, list(range(1, n)))]
    assert [key(e) for e in run(det, s, [])] == ref
    assert [key(e) for e in run(det, s, [130, 131, 170, 203, 333])] == ref
    imps = [e for e in run(det, s, []) if isinstance(e, Impact)]
    assert len(imps) == 2 and not any(i.merged for i in imps)
    assert imps[0].impulse == pytest.approx(H * long.sum(), rel=1e-9)
    assert imps[0].location == pytest.approx((0.01, 0.0))
    assert imps[1].t_start > imps[0].t_end


def test_contact_end_is_not_stretched_by_the_robot_s_force_noise() -> None:
    """On the simulated T-Flex (torque noise 18.5 Nmm, about 0.2 N at the platform) the
    padding samples after a contact are noise around zero. At the controller's 0.2 N
    onset level most contacts would end where a noise sample last crossed it (1-5 ms
    late); with the onset raised to 4 noise deviations each contact spans exactly the
    samples the simulator's contact force covers. The ball is dropped on the still
    platform and every detected contact is compared with the true one."""
    from app.tflex.wrench import ActuatorWrenchSensing
    from sim.hexapod import HexapodPlant
    from sim.hexapod_params import HexapodParams

    plant = HexapodPlant(HexapodParams(), lookahead=True)
    plant.drop_ball(0.3)
    batch = _batch_until(plant, 1.6)
    states = ActuatorWrenchSensing(plant.desc)(batch)
    assert batch.truth is not None
    force = batch.truth.contact_force
    true = true_contacts(force)
    assert len(true) >= 5

    def stretch(noise_factor: float) -> list[float]:
        # the bouncer's defaults: threshold 1 N, onset 0.2 N, pad 5, 40 baseline samples
        det = ImpactDetector(1.0, 5, 40, H, 0.6, 0.2, "next", noise_factor=noise_factor)
        imps = [e for e in run(det, states, []) if isinstance(e, Impact)]
        assert len(imps) == len(true)
        # every sample of the true contact is over the onset; "next" spans first to last
        return [imp.duration / H - (b - a) for imp, (a, b) in zip(imps, true, strict=True)]

    fixed = stretch(4.0)  # a last sample of the true contact may be below the onset: -1
    assert max(fixed) < 0.5 and min(fixed) > -1.5
    assert max(stretch(0.0)) >= 1.0  # the noise at the plain onset level stretches some


def _batch_until(plant: Any, seconds: float) -> Any:
    """The plant's samples up to ``seconds``, in one batch."""
    from app.plant import SampleBatch

    parts: list[SampleBatch] = []
    while not parts or parts[-1].t[-1] < seconds - 1e-9:
        parts.append(plant.read(until=seconds))
    return SampleBatch.concat(parts) if len(parts) > 1 else parts[0]


def test_idle_scan_on_a_drifting_noisy_force() -> None:
    """A force offset that drifts by newtons with noise on it (a robot's model error):
    many samples pass the scan's bound on the least baseline, so the candidates come from
    each sample's own mean; the events are those of the sample-by-sample run."""
    n = 1500
    t = H * np.arange(n)
    rng = np.random.default_rng(11)
    f = 2.0 + 1.5 * np.sin(3.0 * t) + 0.05 * rng.standard_normal(n)
    for k0 in (200, 520, 900, 1300):
        f += pulse(n, k0, 15, 25.0)
    s = states_from_force(f, x=0.01)
    det = ImpactDetector(1.0, 5, 40, H)
    ref = [key(e) for e in run(det, s, list(range(1, n)))]
    assert len([k for k in ref if k[0] == "Impact"]) == 4
    assert [key(e) for e in run(det, s, [])] == ref
    assert [key(e) for e in run(det, s, [260, 700, 701, 1111])] == ref


def test_idle_scan_past_a_lost_force_sample() -> None:
    """A NaN force sample (a lost reading) crosses nowhere and leaves the scan's bound
    alone: the contact after it is found, as sample by sample."""
    n = 400
    f = pulse(n, 300, 15, 25.0)
    f[120] = math.nan
    s = states_from_force(f)
    det = ImpactDetector(1.0, 5, 40, H)
    ref = [key(e) for e in run(det, s, list(range(1, n)))]
    assert len([k for k in ref if k[0] == "Impact"]) == 1
    assert [key(e) for e in run(det, s, [])] == ref


# ------------------------------------------------------------------ baseline scan
def test_baseline_scan_on_fixed_inputs() -> None:
    """The baseline scan alone: no crossing before a full window has been seen (the offset
    is unknown), then the first sample over its window's mean by the threshold; the
    window ends ``pad`` samples before it, and its mean and noise are exact."""
    scan = BaselineScan(threshold=1.0, pad=5, baseline_samples=40)
    f = np.full(120, 3.0)
    f[::2] += 0.25  # 3.25, 3.0, ...: mean 3.125, std 0.125 over any even window
    f[30] = 4.2  # over the last baseline (zero), before a full window: not a contact
    f[80:] = 4.2  # 4.2 - 3.125 > 1 from sample 80 on
    f[[70, 78]] = 4.1  # 4.1 - 3.15 < 1 (70's window holds sample 30): no contact either
    s = states_from_force(f)
    hist, n_clean = np.zeros((0, 7)), 0
    assert scan.scan(hist, n_clean, s, 0, 40, 0.0, warm=False) is None
    assert scan.scan(hist, n_clean, s, 0, 120, 0.0, warm=False) == 80
    # the clean history up to sample 76: its window is samples 31..70 (pad 5 before 76)
    hist, n_clean = scan.push(hist, n_clean, signal_rows(s, 0, 76), 76, clean=True)
    assert hist.shape == (45, 7) and n_clean == 45
    window = scan.window(hist, n_clean)
    assert window[0, 0] == s.t[31] and window[-1, 0] == s.t[70]
    b = scan.mean(hist, n_clean, (0.0,) * 6)
    assert b[0] == math.fsum(f[31:71].tolist()) / 40
    assert scan.noise(hist, n_clean, b, 0.0) == pytest.approx(np.std(f[31:71]), rel=1e-12)
    assert scan.scan(hist, n_clean, s, 76, 120, b[0], warm=True) == 4  # sample 80
    # a contact's samples are not clean: no window until pad + 1 clean samples follow
    hist, n_clean = scan.push(hist, n_clean, signal_rows(s, 76, 80), 4, clean=False)
    assert n_clean == 0 and len(scan.window(hist, n_clean)) == 0
