"""The ``weights`` scenario (thesis section 5.2): standard weights of 100 g and 200 g
placed on and removed from the simulated T-Flex, held at neutral, measured only through
the encoders and the torque feedback (``ActuatorWrenchSensing``).

Sequence per location (thesis: "first in two of the corners, then the middle and finally
the last corner"; here the four corners and the centre): the 200 g weight is placed, after
``hold`` seconds the 100 g weight next to it, then the 100 g is removed, then the 200 g.
Each step is measured differentially (the thesis's reading: the force estimate drifts
slowly, steps are trustworthy): one least-squares fit over the whole record of a slow
polynomial (the drift) plus a jump at every step (``step_changes``).

Mass of a step: ``m = -dFz / g`` (placing a weight pushes down: Fz < 0). Location of the
weight of a step from the moments about the surface centre: ``x = -dMy / dFz``,
``y = dMx / dFz`` (app.tflex.dynamics.impact_location).

Run: ``python -m app.headless.weights [--set name=value ...]`` prints the figures.
"""

from __future__ import annotations

import argparse
import json
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from app.constants import G
from app.tflex.dynamics import impact_location
from app.tflex.wrench import ActuatorWrenchSensing

CORNER = 0.07
"""m: the weights' corner positions, (+-CORNER, +-CORNER), inside the 0.13 m plate."""
BESIDE = 0.03
"""m: the 100 g weight is placed this far from the 200 g one, towards the centre."""
HOLD = 3.0
"""s: time between two steps ("several seconds" in the thesis)."""
SETTLE = 0.4
"""s: skipped after each step (the hand's 0.1 s ramp plus the servo settling)."""


@dataclass(frozen=True, slots=True)
class Step:
    """One placement or removal: at ``t``, ``mass`` kg (negative: removed) at (x, y)."""

    t: float
    mass: float
    x: float
    y: float


def schedule(t0: float = 1.0, hold: float = HOLD) -> list[Step]:
    """The thesis's sequence at the corners and the centre."""
    spots = [(CORNER, CORNER), (-CORNER, CORNER), (0.0, 0.0), (-CORNER, -CORNER), (CORNER, -CORNER)]
    steps: list[Step] = []
    t = t0
    for x, y in spots:
        r = np.hypot(x, y)
        ux, uy = (-x / r, -y / r) if r > 0 else (1.0, 0.0)
        x1, y1 = x + BESIDE * ux, y + BESIDE * uy
        steps += [
            Step(t, 0.2, x, y),
            Step(t + hold, 0.1, x1, y1),
            Step(t + 2 * hold, -0.1, x1, y1),
            Step(t + 3 * hold, -0.2, x, y),
        ]
        t += 4 * hold
    return steps


def step_changes(t: np.ndarray, w: np.ndarray, t_steps: list[float]) -> np.ndarray:
    """The wrench's jump at every step, (n_steps, 6): one least-squares fit over the whole
    record of ``w(t) = a + b t + c t^2 + sum_k dw_k H(t - t_k)`` per axis, leaving out
    ``SETTLE`` after each step (the hand and the servo). The slow polynomial absorbs a
    drift of the model (the thesis's Dahl-hysteresis offset); with 60 s of data it costs
    the steps almost nothing in noise."""
    ts = np.asarray(t_steps)
    keep = np.ones(len(t), dtype=bool)
    for tk in ts:
        keep &= ~((t >= tk - 0.05) & (t < tk + SETTLE))
    tt = t[keep]
    span = max(float(tt.max() - tt.min()), 1e-9)
    u = (tt - tt.min()) / span
    cols = [np.ones_like(u), u, u * u] + [(tt >= tk).astype(float) for tk in ts]
    A = np.stack(cols, axis=1)
    coef, *_ = np.linalg.lstsq(A, w[keep], rcond=None)
    return np.asarray(coef[3:])


def run_weights(params: dict[str, Any] | None = None) -> dict[str, Any]:
    """Run the weights scenario on the MuJoCo T-Flex; ``params`` are ``HexapodParams``
    fields. Returns mass_abs_error_pct {"100g", "200g"} (mean over the steps),
    location_error_mm (mean over the steps), the per-step figures and the speed."""
    from sim.hexapod import HexapodPlant
    from sim.hexapod_params import HexapodParams

    p = HexapodParams(**(params or {}))
    plant = HexapodPlant(p, lookahead=True)
    sensing = ActuatorWrenchSensing(plant.desc)
    steps = schedule()
    t_end = steps[-1].t + HOLD
    handles: dict[tuple[float, float, float], int] = {}
    ts: list[np.ndarray] = []
    ws: list[np.ndarray] = []
    cpu0 = time.process_time()
    t = 0.0
    for st in [*steps, Step(t_end, 0.0, 0.0, 0.0)]:
        # measure up to the step, then put the weight down (or lift it)
        while t < st.t - 0.5 * p.tick:
            b = plant.read(until=st.t - p.tick)
            if len(b) == 0:
                break
            s = sensing(b)
            ts.append(s.t)
            ws.append(s.wrench)
            t = float(b.t[-1]) + p.tick
        key = (abs(st.mass), st.x, st.y)
        if st.mass > 0:
            handles[key] = plant.place_load(st.mass, st.x, st.y)
        elif st.mass < 0:
            plant.remove_load(handles.pop(key))
    cpu = time.process_time() - cpu0
    t_all = np.concatenate(ts)
    w_all = np.concatenate(ws)
    rows = []
    jumps = step_changes(t_all, w_all, [st.t for st in steps])
    for st, dw in zip(steps, jumps, strict=True):
        sign = 1.0 if st.mass > 0 else -1.0
        m_est = -sign * dw[2] / G
        loc = impact_location(dw * sign, min_force=0.1)
        rows.append(
            {
                "t": st.t,
                "mass": abs(st.mass),
                "placed": st.mass > 0,
                "mass_est": float(m_est),
                "err_pct": float(100 * abs(m_est - abs(st.mass)) / abs(st.mass)),
                "loc_true": (st.x, st.y),
                "loc_est": (float(loc[0]), float(loc[1])),
                "loc_err_mm": float(1e3 * np.hypot(loc[0] - st.x, loc[1] - st.y)),
            }
        )
    err = {
        f"{round(1000 * m)}g": float(
            np.array([r["err_pct"] for r in rows if r["mass"] == m], dtype=np.float64).mean()
        )
        for m in (0.1, 0.2)
    }
    loc_err_mm = np.array([r["loc_err_mm"] for r in rows], dtype=np.float64)
    return {
        "mass_abs_error_pct": err,
        "location_error_mm": float(loc_err_mm.mean()),
        "location_error_max_mm": float(loc_err_mm.max()),
        "steps": rows,
        "simulated_s": t_end,
        "realtime_factor": t_end / cpu if cpu > 0 else float("inf"),
        "thesis_mass_abs_error_pct": {"100g": 3.7, "200g": 3.23},
    }


def main(argv: list[str] | None = None) -> int:
    from app.headless.scenarios import parse_value

    ap = argparse.ArgumentParser(description="the weights scenario (thesis 5.2) on the T-Flex")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE")
    ap.add_argument("--json", action="store_true", help="print the whole result as JSON")
    args = ap.parse_args(argv)
    params: dict[str, Any] = {}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep:
            ap.error(f"--set {item!r}: expected NAME=VALUE")
        params[name] = parse_value(value)
    r = run_weights(params)
    if args.json:
        print(json.dumps(r, indent=2))
        return 0
    for row in r["steps"]:
        what = "place " if row["placed"] else "remove"
        print(
            f"t={row['t']:5.1f} s {what} {row['mass'] * 1000:3.0f} g at "
            f"({row['loc_true'][0]:+.3f}, {row['loc_true'][1]:+.3f}): "
            f"{row['mass_est'] * 1000:7.2f} g ({row['err_pct']:.2f} %), "
            f"location error {row['loc_err_mm']:.2f} mm"
        )
    e = r["mass_abs_error_pct"]
    print(
        f"mean abs mass error: 100 g {e['100g']:.2f} %, 200 g {e['200g']:.2f} % "
        "(thesis on the robot: 3.7 %, 3.23 %)"
    )
    print(
        f"location error: mean {r['location_error_mm']:.2f} mm, "
        f"max {r['location_error_max_mm']:.2f} mm"
    )
    print(f"simulated {r['simulated_s']:.0f} s at {r['realtime_factor']:.1f}x real time")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
