"""The bouncer in closed loop with the numpy plants of ``tests.support.bounce_sim``: the apex
converges to the reference, a saturated start climbs, batch size changes nothing, a lost
ball returns the platform to neutral, bad input changes nothing."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from app.bounce.bouncer import Apex, BounceEstimate, BounceParams, Bouncer, Lost
from app.bounce.impacts import Impact, ImpactStart
from app.plant import PlatformLimits, PlatformStates
from tests.support.bounce_sim import BallPlant, IdealCorPlant, Loop, true_apexes

LIMITS = PlatformLimits(stroke=(0.1, 0.1, 0.1), tilt=0.2, velocity=2.0, acceleration=39.0)
TICK = 1e-3


def closed_loop(
    drop: float,
    ref: float,
    duration: float,
    plant: Any = None,
    batch: int | None = None,
    **params: Any,
) -> Loop:
    params.setdefault("force_sample", "instant")  # the numpy plants sample the force
    b = Bouncer(BounceParams(reference_height=ref, **params), LIMITS, TICK)
    p = plant if plant is not None else IdealCorPlant()
    b.arm(drop)
    p.drop(drop)
    loop = Loop(b, p, batch=batch)
    loop.run_until(duration)
    return loop


def estimates(loop: Loop) -> list[BounceEstimate]:
    return [e for e in loop.events if isinstance(e, BounceEstimate)]


@pytest.mark.parametrize(("drop", "ref"), [(1.0, 0.75), (1.0, 0.5), (0.5, 1.0)])
def test_apex_converges_to_the_reference(drop: float, ref: float) -> None:
    loop = closed_loop(drop, ref, 10.0)
    apex = true_apexes(loop.joined())
    assert len(apex) >= 10
    assert np.all(np.abs(apex[3:] - ref) <= 0.025 * ref), apex
    assert abs(np.median(apex[3:]) - ref) <= 0.01 * ref
    assert not any(isinstance(e, Lost) for e in loop.events)
    est = estimates(loop)
    assert all(e.feasible for e in est)
    # the apex events (from the flight times) agree with the true apexes
    seen = np.array([e.apex for e in loop.events if isinstance(e, Apex)])
    assert np.allclose(seen[: len(apex)], apex[: len(seen)], atol=3e-3)


def test_saturated_start_climbs_over_several_bounces() -> None:
    """Drop 0.25 m, reference 1 m with a gentle acceleration limit: the first platform
    velocities are saturated, none is dropped, and the ball climbs to the reference."""
    loop = closed_loop(0.25, 1.0, 10.0, a_max=12.0)
    est = estimates(loop)
    sat = [e.saturated for e in est]
    assert sat[0] and sum(sat) >= 2
    assert all(e.feasible for e in est)
    assert all(0 < e.v_p_commanded < e.v_p_wanted for e in est if e.saturated)
    apex = true_apexes(loop.joined())
    assert np.all(np.diff(apex[: sum(sat) + 1]) > 0)  # climbing
    assert np.all(np.abs(apex[-4:] - 1.0) <= 0.02)
    assert not any(isinstance(e, Lost) for e in loop.events)


def _signature(loop: Loop) -> tuple[list[Any], list[Any]]:
    evs = []
    for e in loop.events:
        if isinstance(e, BounceEstimate | Impact | ImpactStart | Lost | Apex):
            evs.append(
                tuple(
                    tuple(np.asarray(v).ravel().tolist()) if isinstance(v, np.ndarray) else v
                    for v in (getattr(e, f) for f in e.__dataclass_fields__)
                )
            )
    plans = [(p.t.tolist(), p.pose.tolist(), p.twist.tolist()) for p in loop.plans]
    return evs, plans


def test_batch_size_changes_nothing() -> None:
    """One sample per step (live 1 kHz), odd fixed batches, and hint-sized lookahead
    batches give identical events and plans."""
    runs = [closed_loop(1.0, 0.75, 3.0, batch=b) for b in (1, 37, None)]
    assert len(runs[2].records) < 40  # lookahead: a few steps per bounce
    ref = _signature(runs[0])
    assert len(ref[1]) >= 3
    for other in runs[1:]:
        evs, plans = _signature(other)  # a lookahead run may end past the duration
        assert evs[: len(ref[0])] == ref[0]
        assert plans[: len(ref[1])] == ref[1]


def test_lost_ball_returns_platform_to_neutral() -> None:
    plant = IdealCorPlant()
    loop = closed_loop(1.0, 0.75, 2.0, plant=plant)
    assert len(estimates(loop)) >= 2
    plant.s.mode = "none"  # the ball is taken away in flight
    loop.run_until(4.0)
    lost = [e for e in loop.events if isinstance(e, Lost)]
    assert len(lost) == 1
    assert loop.bouncer.phase == "lost"
    last = loop.plans[-1]
    assert last.t[0] > lost[0].t - 0.0011
    assert last.pose[-1, 2] == 0.0 and last.twist[-1, 2] == 0.0
    smp = loop.joined()
    assert abs(smp.pose[-1, 2]) < 1e-9 and np.all(np.abs(smp.pose[:, 2]) <= 0.1)


def test_reference_change_is_followed() -> None:
    loop = closed_loop(1.0, 0.75, 5.0)
    loop.bouncer.set_reference(0.5)
    loop.run_until(12.0)
    apex = true_apexes(loop.joined())
    assert np.all(np.abs(apex[-5:] - 0.5) <= 0.01)


def test_lumped_spring_damper_plant() -> None:
    """The thesis's lumped plant at its 1 ms step (semi-implicit Euler, as MuJoCo): the
    contact's COR depends on where between two steps it begins (0.70-0.73 for
    k_c = 3000, d_c = 3), so the apex scatters by a few percent around the reference;
    the ball keeps bouncing and the median stays close."""
    loop = closed_loop(1.0, 0.75, 10.0, plant=BallPlant(k_c=3000.0, d_c=3.0))
    apex = true_apexes(loop.joined())
    assert len(apex) >= 10
    assert abs(np.median(apex[2:]) - 0.75) < 0.015
    assert np.all(np.abs(apex[2:] - 0.75) < 0.1 * 0.75)
    assert not any(isinstance(e, Lost) for e in loop.events)


def test_sprung_plate_plant() -> None:
    """A 10 kg plate on k_s = 2000 N/m, d_s = 20 Ns/m above the prescribed point (table
    3.1) driven without compensation: it rings at 2.2 Hz and meets the ball at the wrong
    velocity. The controller measures the plate's velocity at each contact, so the COR
    stays right, but the plate misses the commanded velocity; the ball keeps bouncing."""
    plant = BallPlant(k_c=3000.0, d_c=3.0, plate_mass=10.0)
    loop = closed_loop(1.0, 0.75, 8.0, plant=plant)
    est = estimates(loop)
    assert len(est) >= 8
    assert not any(isinstance(e, Lost) for e in loop.events)
    assert all(0.6 < e.e < 0.8 for e in est)


def _merged_states() -> PlatformStates:
    """An armed drop from 1 m: a full contact, then a low hop that merges (two peaks)."""
    n = 700
    t = TICK * np.arange(1, n + 1, dtype=np.float64)
    f = np.zeros(n)
    k0 = 451
    k = np.arange(12)
    f[k0 : k0 + 12] += 60.0 * np.sin(np.pi * (k + 0.5) / 12)
    f[k0 + 10 : k0 + 24] += 20.0 * np.sin(np.pi * (np.arange(14) + 0.5) / 14)
    w = np.zeros((n, 6))
    w[:, 2] = -f
    return PlatformStates(t, np.zeros((n, 6)), np.zeros((n, 6)), w)


def test_merged_bounce_reaction() -> None:
    """Each half gets its estimate and a plan; the merged half does not move the COR."""
    b = Bouncer(BounceParams(force_sample="instant"), LIMITS, TICK)
    b.arm(1.0)
    s = _merged_states()
    pos, plans = 0, 0
    evs: list[object] = []
    while pos < len(s):
        sub = PlatformStates(s.t[pos:], s.pose[pos:], s.twist[pos:], s.wrench[pos:])
        out = b.step(sub)
        evs.extend(out.events)
        plans += out.plan is not None
        pos += out.consumed
    est = [e for e in evs if isinstance(e, BounceEstimate)]
    assert len(est) == 2 and all(e.merged for e in est)
    assert est[0].e == est[1].e == pytest.approx(BounceParams().e_init)
    assert est[1].index == 1 and plans >= 2


def test_bad_input_changes_nothing() -> None:
    b = Bouncer(BounceParams(), LIMITS, TICK)
    with pytest.raises(ValueError, match="drop height"):
        b.arm(-1.0)
    assert b.phase == "idle"
    b.arm(1.0)
    with pytest.raises(ValueError, match="reference height"):
        b.set_reference(10.0)
    assert b.reference_height == 0.75 and b.phase == "armed"
    with pytest.raises(ValidationError, match="threshold"):
        BounceParams(threshold=-1.0)
    with pytest.raises(ValidationError, match="k_sigma_typo"):
        BounceParams(**{"k_sigma_typo": 1.0})
    with pytest.raises(ValueError, match="tick"):
        Bouncer(BounceParams(), LIMITS, 0.0)
