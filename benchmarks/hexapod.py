"""Speed figures of the simulated T-Flex (benchmark, not a test): CPU time of one process.

``python -m benchmarks.hexapod [--seconds 20]`` prints
- the plant alone (MuJoCo rollout, servo, sensors) against real time, ball bouncing on the
  still platform, read in lookahead batches of 0.5 s;
- the floor: the bare plant's stepping, microseconds per sample;
- the sensing (FK, Jacobian, pinocchio inverse dynamics, wrench) per sample, on the same
  batches (p50, p95 over the batches), and per sample when fed one sample at a time (the
  live 1 kHz path, ``app.tflex.live_wrench``; p50, p95 over the samples), on the still
  platform and on the closed loop's first 2 s (the platform moving to hit the ball); each
  p50 also over the floor's figure;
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

import numpy as np

from app.plant import SampleBatch
from app.tflex.wrench import ActuatorWrenchSensing


def bench(seconds: float = 20.0) -> dict[str, float]:
    from sim.hexapod import HexapodPlant
    from sim.hexapod_params import HexapodParams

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
    # the floor: the bare plant's stepping, per sample
    out["plant_us_per_sample"] = 1e6 * cpu / n
    sens = ActuatorWrenchSensing(plant.desc)
    per_batch = []
    for b in batches:
        t0 = time.process_time()
        sens(b)
        per_batch.append(1e6 * (time.process_time() - t0) / len(b))
    out["sensing_us_per_sample_batched"] = float(
        np.sum(np.multiply(per_batch, _lengths(batches))) / n
    )
    out.update(_spread("sensing_us_per_sample_batched", per_batch))
    # the live path, one sample a call: on the still platform, then on the closed loop's
    out.update(_live(batches[:2], "sensing_us_per_sample_live"))
    from app.station.loop import build_loop

    loop = build_loop("hexapod", {"ball": "tube"}, {}, lookahead=True)
    loop.set_reference(0.5)
    loop.arm(0.5)
    loop.plant.drop_ball(0.5)
    moving = []
    t0 = time.process_time()
    while loop.t < seconds:
        tick = loop.step()
        if loop.t < 2.0 and len(tick.batch):
            moving.append(tick.batch)
    out["closed_loop_realtime_factor"] = loop.t / (time.process_time() - t0)
    # the figure beside its floor from the same run: the closed loop against the bare plant
    out["closed_loop_over_plant"] = (
        out["closed_loop_realtime_factor"] / out["plant_realtime_factor"]
    )
    out.update(_live(moving, "sensing_us_per_sample_live_moving"))
    floor = out["plant_us_per_sample"]
    for key in ("batched", "live", "live_moving"):
        out[f"sensing_{key}_p50_over_plant"] = out[f"sensing_us_per_sample_{key}_p50"] / floor
    return out


def _row(b: SampleBatch, i: int) -> SampleBatch:
    s = slice(i, i + 1)
    return SampleBatch(b.t[s], b.q[s], b.qd[s], b.tau[s])


def _lengths(batches: list[SampleBatch]) -> list[int]:
    return [len(b) for b in batches]


def _spread(name: str, us: list[float]) -> dict[str, float]:
    """p50 and p95 of per-sample figures, and how many there were."""
    return {
        f"{name}_p50": float(np.percentile(us, 50)),
        f"{name}_p95": float(np.percentile(us, 95)),
        f"{name}_count": float(len(us)),
    }


def _live(batches: list[SampleBatch], name: str) -> dict[str, float]:
    """The live path: the samples of ``batches`` one a call to a fresh block, each timed;
    the first sample (no history: the batched path) and those the live path handed to the
    batched FK are counted apart."""
    sens = ActuatorWrenchSensing()
    us = []
    for b in batches:
        for i in range(len(b)):
            row = _row(b, i)
            k = sens.live_samples
            t0 = time.process_time()
            sens(row)
            dt = time.process_time() - t0
            if sens.live_samples > k:
                us.append(1e6 * dt)
    total = sum(len(b) for b in batches)
    return {
        name: float(np.mean(us)),
        **_spread(name, us),
        f"{name}_not_live": float(total - len(us)),
    }


def bounce(
    seconds: float, plant_params: dict[str, object], drop: float = 0.5, reference: float = 0.5
) -> dict[str, object]:
    """hexapod-1d closed loop with the online impulse-gain calibration applied (what the
    station's run adds once it wires ``OnlineCalibration``): gain estimate, apexes."""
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
