"""Speed figures of the lumped 1D plant: the bare C rollout and the lookahead read rate.

:func:`bare_steps_per_second` is the yardstick a sweep's speed is measured against (the
same model stepped in C with nothing else); :func:`main` (``python -m sim.lumped_bench``)
prints it beside the lookahead plant's read rate and its time in C and in Python.
"""

from __future__ import annotations

import time
from typing import Any

import mujoco
import mujoco.rollout
import numpy as np

from sim.lumped_model import JOINT_BALL, LumpedParams, build_model_1d
from sim.rollout import FSTATE


def bare_steps_per_second(
    params: LumpedParams, seconds: float = 3.0, threads: int = 1, min_wall: float = 0.3
) -> float:
    """Samples (ticks) per second of a bare C rollout of the same model, all threads
    together; with ``substeps`` 1 (the default) the same as MuJoCo steps per second.
    The coarse model throughout (``contact_substeps`` not applied): the yardstick.

    The ball is dropped from 1 m on the still platform and bounces for ``seconds`` of plant
    time per thread, one trajectory per thread (``mujoco.rollout``, a persistent pool,
    warmed up); repeated until ``min_wall`` seconds of wall time have passed, so that a
    short run is not dominated by starting the threads. The yardstick for a sweep's speed
    figure; it measures, it does not simulate anything the station uses."""
    if seconds <= 0 or threads < 1:
        raise ValueError(f"seconds {seconds} and threads {threads} must be positive")
    model = build_model_1d(params)
    data = [mujoco.MjData(model) for _ in range(threads)]
    jb = model.jnt_qposadr[model.joint(JOINT_BALL).id]
    data[0].qpos[jb] = 1.0
    s0 = np.empty(mujoco.mj_stateSize(model, FSTATE))
    mujoco.mj_getState(model, data[0], s0, FSTATE)
    nstep = max(1, round(seconds / params.timestep)) * params.substeps
    init = np.tile(s0, (threads, 1))
    ctrl = np.zeros((threads, nstep, model.nu))
    state = np.empty((threads, nstep, len(s0)))
    sens = np.empty((threads, nstep, model.nsensordata))
    with mujoco.rollout.Rollout(nthread=threads if threads > 1 else 0) as runner:
        runner.rollout(model, data, init, ctrl[:, : min(nstep, 100)])  # warm-up
        runs, wall = 0, 0.0
        while wall < min_wall or runs == 0:
            t0 = time.perf_counter()
            runner.rollout(model, data, init, ctrl, state=state, sensordata=sens)
            wall += time.perf_counter() - t0
            runs += 1
    return runs * threads * nstep / params.substeps / wall


class _TimedRunner:
    """A rollout runner that adds up the wall time spent in C (for :func:`main`)."""

    def __init__(self, runner: mujoco.rollout.Rollout) -> None:
        self.runner = runner
        self.wall = 0.0

    def rollout(self, *args: Any, **kwargs: Any) -> Any:
        t0 = time.perf_counter()
        out = self.runner.rollout(*args, **kwargs)
        self.wall += time.perf_counter() - t0
        return out

    def close(self) -> None:
        self.runner.close()


def main(seconds: float = 3.0) -> None:
    """Print the lookahead read rate, its time in C and in Python, and the bare C rollout
    (``python -m sim.lumped_bench``). The ball is dropped from 1 m about once a plant
    second (its first bounce with its flight), with and without contact substeps."""
    from sim.lumped import LumpedPlant1D  # (sim.lumped imports this module)

    p = LumpedParams()
    for threads in (1, 2):
        rate = bare_steps_per_second(p, seconds, threads, min_wall=1.0)
        print(f"bare rollout, {threads} thread(s): {rate:,.0f} steps/s")
    runs = [(ticks, p) for ticks in (1, 10, 100, 250, 1000)]
    runs += [(ticks, p.model_copy(update={"contact_substeps": 1})) for ticks in (1, 250)]
    for ticks, q in runs:
        plant = LumpedPlant1D(q, lookahead=True, chunk=ticks * p.timestep)
        engine = plant._engine
        assert engine.runner is not None
        timed = _TimedRunner(engine.runner)
        engine.runner = timed
        plant.drop_ball(1.0)
        calls, n, next_drop, t0 = 0, 0, 1.0, time.perf_counter()
        while time.perf_counter() - t0 < 1.0:
            n += len(plant.read())
            calls += 1
            if plant.t >= next_drop:  # about a drop a second: bouncing, not resting
                plant.drop_ball(1.0)
                next_drop = plant.t + 1.0
        wall = time.perf_counter() - t0
        plant.close()
        print(
            f"contact substeps {q.contact_substeps:2d}, lookahead read of {ticks:4d} ticks: "
            f"{n / wall:9,.0f} ticks/s; per call "
            f"{1e6 * timed.wall / calls:7.1f} us in C, {1e6 * (wall - timed.wall) / calls:5.1f} us "
            f"in Python ({n / timed.wall:,.0f} ticks/s in C)"
        )


if __name__ == "__main__":
    main()
