"""The live path of the actuator wrench (one sample a call, app.tflex.live_wrench) against
the batched path on the same samples: a bouncing ball on a moving platform, small
batches, a rewind, and a jump that the live path hands to the batched FK."""

from __future__ import annotations

import numpy as np
import pytest

from app.plant import PlatformStates, SampleBatch
from app.station.loop import build_loop
from app.tflex.description import TFLEX
from app.tflex.kinematics import ik
from app.tflex.wrench import ActuatorWrenchSensing

FORCE_TOL = 1e-6
"""N: live against batched (the FK's 1e-10 rad tolerance and rounding; measured 1.7e-8 N)."""
MOMENT_TOL = 1e-8
"""N m, the same (measured 5e-12 N m)."""


@pytest.fixture(scope="module")
def bouncing() -> SampleBatch:
    """1.2 s of the closed loop on the simulated T-Flex: the ball's first impacts, the
    platform moving to hit it."""
    loop = build_loop("hexapod", {"ball": "tube"}, {}, lookahead=True)
    loop.set_reference(0.4)
    loop.arm(0.3)
    loop.plant.drop_ball(0.3)
    parts = []
    while loop.t < 1.2:
        b = loop.step().batch
        if len(b):
            parts.append(b)
    cat = [np.concatenate([getattr(b, f) for b in parts]) for f in ("t", "q", "qd", "tau")]
    return SampleBatch(*cat)


def rows(b: SampleBatch, start: int = 0, stop: int | None = None, n: int = 1) -> list[SampleBatch]:
    stop = len(b) if stop is None else stop
    return [
        SampleBatch(b.t[i : i + n], b.q[i : i + n], b.qd[i : i + n], b.tau[i : i + n])
        for i in range(start, stop, n)
    ]


def cat(states: list[PlatformStates]) -> dict[str, np.ndarray]:
    return {f: np.concatenate([getattr(s, f) for s in states]) for f in ("pose", "wrench")}


def assert_close(live: dict[str, np.ndarray], ref: PlatformStates) -> None:
    dw = np.abs(live["wrench"] - ref.wrench)
    assert dw[:, :3].max() < FORCE_TOL, dw[:, :3].max()
    assert dw[:, 3:].max() < MOMENT_TOL, dw[:, 3:].max()
    assert np.abs(live["pose"] - ref.pose).max() < 1e-9


def test_the_platform_moves_and_the_ball_hits_it(bouncing: SampleBatch) -> None:
    ref = ActuatorWrenchSensing()(bouncing)
    assert np.ptp(ref.pose[:, 2]) > 5e-3  # mm of stroke: the predictor has work to do
    assert ref.wrench[:, 2].min() < -20.0  # impacts: tens of newtons


def test_one_sample_at_a_time_equals_the_batch(bouncing: SampleBatch) -> None:
    ref = ActuatorWrenchSensing()(bouncing)
    sens = ActuatorWrenchSensing()
    live = cat([sens(r) for r in rows(bouncing)])
    assert sens.live_samples == len(bouncing) - 1  # all but the first sample
    assert_close(live, ref)


def test_small_batches_go_the_live_way_and_equal_the_batch(bouncing: SampleBatch) -> None:
    ref = ActuatorWrenchSensing()(bouncing)
    sens = ActuatorWrenchSensing()
    first = sens(rows(bouncing, 0, 1)[0])
    live = cat([first, *(sens(r) for r in rows(bouncing, 1, None, 3))])
    assert sens.live_samples == len(bouncing) - 1
    assert_close(live, ref)


def test_a_rewind_after_live_samples_starts_from_the_right_one(bouncing: SampleBatch) -> None:
    sens = ActuatorWrenchSensing()
    for r in rows(bouncing, 0, 400):
        sens(r)
    again = sens(
        SampleBatch(*(a[395:600] for a in (bouncing.t, bouncing.q, bouncing.qd, bouncing.tau)))
    )
    ref = ActuatorWrenchSensing()(
        SampleBatch(bouncing.t[:600], bouncing.q[:600], bouncing.qd[:600], bouncing.tau[:600])
    )
    assert np.abs(again.wrench - ref.wrench[395:600]).max() < FORCE_TOL
    assert np.abs(again.pose - ref.pose[395:600]).max() < 1e-9


def test_a_jump_goes_to_the_batched_fk(bouncing: SampleBatch) -> None:
    """A sample 20 mm away from the last one (no predictor reaches it in four steps)."""
    b = bouncing
    th = ik(TFLEX, np.array([0.0, 0.0, 0.02, 0.0, 0.0, 0.0]))
    jump = SampleBatch(b.t[100:101], th[None], b.qd[100:101], b.tau[100:101])
    seq = [*rows(b, 0, 100), jump]
    sens = ActuatorWrenchSensing()
    live = cat([sens(r) for r in seq])
    assert sens.live_samples == 99
    whole = SampleBatch(
        *(np.concatenate([getattr(r, f) for r in seq]) for f in ("t", "q", "qd", "tau"))
    )
    assert_close(live, ActuatorWrenchSensing()(whole))
    assert abs(live["pose"][-1, 2] - 0.02) < 1e-9


def test_the_station_loop_on_a_paced_plant_senses_the_live_way() -> None:
    """A paced plant (the robot behind the bridge: one sample a read) goes through the
    live path from its second sample on."""
    loop = build_loop("hexapod", {"ball": "tube"}, {}, lookahead=False)
    loop.set_reference(0.4)
    loop.arm(0.3)
    loop.plant.drop_ball(0.3)
    n = sum(len(loop.step().batch) for _ in range(300))
    est = loop.estimator
    assert isinstance(est, ActuatorWrenchSensing)
    assert n == 300 and est.live_samples == n - 1
