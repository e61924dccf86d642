"""Speed figures of the simulated T-Flex (benchmark, not a test): CPU time of one process.

``python -m app.tflex.bench [--seconds 20]`` prints
- the plant alone (MuJoCo rollout, servo, sensors) against real time, ball bouncing on the
  still platform, read in lookahead batches of 0.5 s;
- the sensing (FK, Jacobian, pinocchio inverse dynamics, wrench) per sample, on the same
  batches, and per sample when fed one sample at a time (the live 1 kHz path);
- the closed loop ``hexapod-1d`` (plant, sensing, bouncer, guard), if the station loop is
  importable, against real time.
"""

from __future__ import annotations

import argparse
import time

from app.plant import SampleBatch
from app.tflex.sensing import TFlexSensing


def bench(seconds: float = 20.0) -> dict[str, float]:
    from sim.hexapod import HexapodParams, HexapodPlant

    out: dict[str, float] = {}
    plant = HexapodPlant(HexapodParams(), lookahead=True)
    plant.drop_ball(0.5)
    t0 = time.process_time()
    batches = []
    t = 0.5
    while t <= seconds + 1e-9:
        batches.append(plant.read(until=t - 0.001))
        t += 0.5
    cpu = time.process_time() - t0
    n = sum(len(b) for b in batches)
    out["plant_realtime_factor"] = n * plant.spec.tick / cpu
    sens = TFlexSensing(plant.desc)
    t0 = time.process_time()
    for b in batches:
        sens(b)
    out["sensing_us_per_sample_batched"] = 1e6 * (time.process_time() - t0) / n
    sens.reset()
    k = 0
    t0 = time.process_time()
    for b in batches[:2]:
        for i in range(len(b)):
            sens(b.head(i + 1) if i == 0 else _row(b, i))
            k += 1
    out["sensing_us_per_sample_live"] = 1e6 * (time.process_time() - t0) / k
    try:
        from app.station.loop import build_loop
    except ImportError:
        return out
    loop = build_loop("hexapod", {"ball": "tube"}, {}, lookahead=True)
    loop.set_reference(0.5)
    loop.arm(0.5)
    loop.plant.drop_ball(0.5)
    t0 = time.process_time()
    while loop.t < seconds:
        loop.step()
    out["closed_loop_realtime_factor"] = loop.t / (time.process_time() - t0)
    return out


def _row(b: SampleBatch, i: int) -> SampleBatch:
    s = slice(i, i + 1)
    return SampleBatch(b.t[s], b.q[s], b.qd[s], b.tau[s])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="speed of the simulated T-Flex")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds")
    args = ap.parse_args(argv)
    for key, value in bench(args.seconds).items():
        print(f"{key:32s} {value:10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
