"""The lumped plants' rollout engine (sim/rollout.py): its models, helpers and state layout."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from app.plant import SetpointHorizon
from sim.lumped import LumpedParams, LumpedPlant1D
from sim.lumped2d import Lumped2DParams, LumpedPlant2D
from sim.rollout import FSTATE, state_columns, tick_mean, weighted_sum


def _bounce(plant: LumpedPlant1D | LumpedPlant2D, seconds: float) -> int:
    """Drop the ball on the still platform and read ``seconds``; the contact samples."""
    h = plant.spec.tick
    t = np.arange(1, round(seconds / h) + 1) * h
    plant.command(SetpointHorizon(t, np.zeros((len(t), 6))))
    plant.drop_ball(0.4)
    contacts = 0
    while plant.t < seconds - h / 2:
        batch = plant.read(until=seconds)
        assert batch.truth is not None
        contacts += int(np.count_nonzero(batch.truth.contact_force))
    return contacts


@pytest.mark.parametrize("two_d", [False, True])
def test_no_shared_model_changes_its_step(two_d: bool) -> None:
    """Contacts start on a shortened step (a model of the engine's own for it), while the
    plant's model, the fine model and the flight model keep the steps they were built with."""
    plant = (
        LumpedPlant2D(Lumped2DParams(), lookahead=True)
        if two_d
        else LumpedPlant1D(LumpedParams(), lookahead=True)
    )
    engine = plant._engine
    models = [engine._m, engine._mf, engine._mc]
    before = [float(m.opt.timestep) for m in models]
    assert before[1] == pytest.approx(before[0] / plant.params.contact_substeps, rel=1e-12)
    assert _bounce(plant, 1.0) > 10
    assert [float(m.opt.timestep) for m in models] == before
    assert all(m is not engine._short._model for m in models)
    plant.close()


def test_tick_mean_keeps_exact_negatives() -> None:
    rng = np.random.default_rng(3)
    f = rng.normal(size=40) * 1e3
    x = np.column_stack((-f, f))
    m = tick_mean(x, 10)
    assert m.shape == (4, 2)
    np.testing.assert_array_equal(m[:, 0], -m[:, 1])
    np.testing.assert_allclose(m[:, 1], f.reshape(4, 10).mean(axis=1), rtol=1e-14)
    w = rng.uniform(size=11)
    s = weighted_sum(np.column_stack((-f[:11], f[:11])), w)
    assert s.shape == (1, 2)
    assert s[0, 0] == -s[0, 1]
    assert s[0, 1] == pytest.approx(float(w @ f[:11]), rel=1e-13)


def test_state_columns_are_mujocos_layout() -> None:
    plant = LumpedPlant2D(Lumped2DParams())
    m, d = plant._m, plant._d
    d.qpos[:] = np.arange(1, m.nq + 1) * 0.01
    d.qvel[:] = -np.arange(1, m.nv + 1)
    s = np.empty(mujoco.mj_stateSize(m, FSTATE))
    mujoco.mj_getState(m, d, s, FSTATE)
    qs, vs = state_columns(m)
    np.testing.assert_array_equal(s[qs], d.qpos)
    np.testing.assert_array_equal(s[vs], d.qvel)
    plant.close()
