"""Speed figures of the simulated T-Flex (benchmark, not a test): CPU time of one process.

``python -m benchmarks.hexapod [--seconds 20]`` prints
- the plant alone (MuJoCo rollout, servo, sensors) against real time, ball bouncing on the
  still platform, read in lookahead batches of 0.5 s;
- the sensing (FK, Jacobian, pinocchio inverse dynamics, wrench) per sample, on the same
  batches, and per sample when fed one sample at a time (the live 1 kHz path);
- the closed loop ``hexapod-1d`` (plant, sensing, bouncer, guard) against real time, and
  its ratio to the bare plant's (the floor, measured in the same run).

``--json FILE`` writes the figures as JSON too.

``python -m benchmarks.hexapod --bounce --seconds 60 [--set impulse_gain=0.69]`` runs the
closed loop with the online impulse-gain calibration applied and prints its figures.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Mapping
from pathlib import Path

from app.plant import SampleBatch
from app.tflex.wrench import ActuatorWrenchSensing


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
    sens = ActuatorWrenchSensing(plant.desc)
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
    from app.station.loop import build_loop

    loop = build_loop("hexapod", {"ball": "tube"}, {}, lookahead=True)
    loop.set_reference(0.5)
    loop.arm(0.5)
    loop.plant.drop_ball(0.5)
    t0 = time.process_time()
    while loop.t < seconds:
        loop.step()
    out["closed_loop_realtime_factor"] = loop.t / (time.process_time() - t0)
    # the figure beside its floor from the same run: the closed loop against the bare plant
    out["closed_loop_over_plant"] = (
        out["closed_loop_realtime_factor"] / out["plant_realtime_factor"]
    )
    return out


def _row(b: SampleBatch, i: int) -> SampleBatch:
    s = slice(i, i + 1)
    return SampleBatch(b.t[s], b.q[s], b.qd[s], b.tau[s])


def bounce(
    seconds: float, plant_params: dict[str, object], drop: float = 0.5, reference: float = 0.5
) -> dict[str, object]:
    """hexapod-1d closed loop with the online impulse-gain calibration applied (what the
    station's run adds once it wires ``OnlineCalibration``): gain estimate, apexes."""
    import numpy as np

    from app.bounce.calibration import OnlineCalibration
    from app.station.loop import build_loop

    loop = build_loop("hexapod", {"ball": "tube", **plant_params}, {}, lookahead=True)
    cal = OnlineCalibration()
    loop.set_reference(reference)
    loop.arm(drop)
    cal.arm(drop)
    loop.plant.drop_ball(drop)
    z, f = [], []
    t0 = time.process_time()
    while loop.t < seconds:
        tick = loop.step()
        cal.observe(tick.events, loop.bouncer)
        if len(tick.batch) and tick.batch.truth is not None:
            z.append(tick.batch.truth.ball_pos[:, 2])
            f.append(tick.batch.truth.contact_force)
    cpu = time.process_time() - t0
    zz, ff = np.concatenate(z), np.concatenate(f)
    edges = np.flatnonzero(np.diff((ff > 0).astype(int)))
    apex = np.array([zz[a:b].max() for a, b in zip(edges[1::2], edges[2::2], strict=False)])
    est = cal.estimate
    return {
        "bounces": len(apex) + 1,
        "apex_median_after_10": float(np.median(apex[10:])) if len(apex) > 10 else float("nan"),
        "apex_rel_error_pct": float(100 * (np.median(apex[10:]) - reference) / reference)
        if len(apex) > 10
        else float("nan"),
        "impulse_gain_estimate": None if est is None else est.gain,
        "impulse_gain_std": None if est is None else est.gain_std,
        "realtime_factor": loop.t / cpu,
    }


def main(argv: list[str] | None = None) -> int:
    from app.headless.scenarios import parse_value

    ap = argparse.ArgumentParser(description="speed of the simulated T-Flex")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds")
    ap.add_argument(
        "--bounce", action="store_true", help="closed loop with the online calibration instead"
    )
    ap.add_argument("--reference", type=float, default=0.5)
    ap.add_argument("--drop", type=float, default=0.5)
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    if args.bounce:
        params = {}
        for item in args.set:
            name, sep, value = item.partition("=")
            if not sep:
                ap.error(f"--set {item!r}: expected NAME=VALUE")
            params[name] = parse_value(value)
        res: Mapping[str, object] = bounce(args.seconds, params, args.drop, args.reference)
        for key, v in res.items():
            print(f"{key:32s} {v}")
    else:
        res = figures = bench(args.seconds)
        for key, value in figures.items():
            print(f"{key:32s} {value:10.2f}")
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
