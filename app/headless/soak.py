"""``tflex soak``: an operator's booth day, accelerated, through the station's own runtime.

The day's script (:mod:`app.headless.soak_script`) is played against the same
:class:`~app.station.runtime.StationRuntime` and :class:`~app.station.loop.ControlLoop`
that ``tflex serve`` runs (built by :func:`app.station.loop.build_loop`, the loop period
and the simulator's batch from :class:`~app.station.settings.StationSettings`), each
request put through :meth:`StationRuntime.submit` as the operator's page does; only the
pacing is gone: :meth:`StationRuntime.tick_once` is called back to back and the day runs
on the plant's simulated clock.

Between runs, at idle, a new ball or a fault switched on or off rebuilds the plant with
the new parameters through the registry (:func:`app.plants.make_plant`) and puts it into
the loop as a mode switch does (``ControlLoop.set_mode``): the station then resets.

The figures (:func:`summary`): ``unplanned_losses`` are the runs that ended with the ball
down while the operator had not stopped (the controller lost it, or a fault stopped the
platform); ``longest_streak`` the most bounces between two of them; ``apex_within_5pct``
over the settled bounces (from the ``SETTLE_SKIP`` -th apex after a drop or a reference
change on; the skipped ones are counted); ``rss_mb`` the process's resident memory
(psutil) at the start and the end and its least-squares slope per simulated hour.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import psutil

from app.estimation import estimator_for
from app.headless.soak_script import Run, ScriptParams, World, day_runs
from app.plant import Plant
from app.plants import make_plant, params_model, plant_for_mode
from app.station.guard import SetpointGuard
from app.station.loop import ControlLoop, build_loop
from app.station.runtime import StationRuntime
from app.station.settings import StationSettings
from app.station.state import Action, OperatorSettings, Request, StationState

SOAK_PLANTS = ("lumped", "hexapod")
SOAK_PROFILE = "realistic"
"""The T-Flex's world for the day: drawn from the seed, unknown to the controller (issue
16; the registry's default may stay ``nominal`` for the regression figures)."""
SETTLE_SKIP = 5
"""Apexes after a drop or a reference change that are not yet settled."""
POLL_TICKS = 20
"""Ticks between reads of the runtime's events (it keeps the newest 512)."""
PROGRESS_S = 5.0
"""Simulated seconds between progress reports (and at every run's end)."""
RSS_EVERY_S = 60.0
"""Simulated seconds between memory samples."""
AFTER_END_S = 1.0
"""Simulated seconds between the run's end (stop, e-stop, loss) and the reset."""


def contact_damping(cor: float, k: float, m: float) -> float:
    """The damping of a linear spring-damper contact with restitution ``cor``:
    :math:`e = \\exp(-\\pi\\zeta/\\sqrt{1-\\zeta^2})`, so
    :math:`\\zeta = -\\ln e/\\sqrt{\\pi^2 + \\ln^2 e}` and :math:`d = 2\\zeta\\sqrt{k m}`."""
    ln = math.log(cor)
    zeta = -ln / math.sqrt(math.pi * math.pi + ln * ln)
    return 2.0 * zeta * math.sqrt(k * m)


def plant_params(plant: str, world: World, base: dict[str, Any], seed: int) -> dict[str, Any]:
    """The plant's parameters for ``world``: the ball (the lumped models: ``m_b`` and the
    contact damping for its COR; the T-Flex: ball ``draw`` of its seed's world) and the
    faults its parameters know."""
    fields = frozenset(params_model(plant).model_fields)
    out = dict(base)
    if "m_b" in fields:
        k = float(out.get("k_c", params_model(plant).model_fields["k_c"].default))
        out["m_b"] = world.m_b
        out["d_c"] = round(contact_damping(world.cor, k, world.m_b), 4)
    if "ball_draw" in fields:
        out["ball_draw"] = world.draw  # the T-Flex's world draws its own balls
    if "seed" in fields:
        out.setdefault("seed", seed)
    for name in ("impulse_gain", "tube_mass", "model_drift", "latency"):
        if name in fields:
            out.pop(name, None)
    out.update(world.fault_params(fields))
    return out


def station_period(plant: str) -> tuple[float, float | None]:
    """The loop period and the simulator's batch (``pace``) that ``tflex serve`` uses by
    default (``StationSettings``: ``sim_batch_s`` on the T-Flex simulator, which it
    steps that many seconds a tick; ``loop_period_s`` on the lumped plant, paced per
    sample)."""
    f = StationSettings.model_fields
    if plant == "hexapod":
        batch = float(f["sim_batch_s"].default)
        return batch, batch
    return float(f["loop_period_s"].default), None


@dataclass
class DayRecord:
    """What the day produced, on the day's clock (simulated seconds since its start)."""

    apexes: list[tuple[float, float, float, bool]] = field(default_factory=list)
    """(t, apex, reference, settled)"""
    gains: list[tuple[float, float, float]] = field(default_factory=list)
    """(t, impulse gain in use, filtered COR) at each bounce estimate"""
    gain_errors: list[float] = field(default_factory=list)
    """the gain in use over the plant's true gain, less 1, at each bounce estimate"""
    events: list[tuple[float, str]] = field(default_factory=list)
    losses: list[tuple[float, str]] = field(default_factory=list)
    faults: Counter[str] = field(default_factory=Counter)
    rss: list[tuple[float, float]] = field(default_factory=list)
    runs: int = 0
    bounces: int = 0
    saturated: int = 0
    streak: int = 0
    longest_streak: int = 0


class Soak:
    """One day on one plant: the runtime, the script and the record."""

    def __init__(
        self,
        hours: float,
        plant: str = "lumped",
        seed: int = 0,
        script: ScriptParams | None = None,
        base: dict[str, Any] | None = None,
    ) -> None:
        """``base``: plant parameters the day starts from (the T-Flex's ``profile``:
        ``SOAK_PROFILE`` unless given); the ball and the faults are the script's."""
        if plant not in SOAK_PLANTS:
            raise ValueError(f"unknown soak plant {plant!r}; known: {', '.join(SOAK_PLANTS)}")
        if not 0 < hours <= 24:
            raise ValueError(f"hours must be in (0, 24], got {hours}")
        self.hours, self.plant, self.seed = hours, plant, seed
        self.period, pace = station_period(plant)
        self.lookahead = pace is not None
        self.world = World()
        self._mode = "1d"
        self.base: dict[str, Any] = dict(base or {})
        if "profile" in params_model(plant).model_fields:
            self.base.setdefault("profile", SOAK_PROFILE)
        self.loop: ControlLoop = build_loop(plant, plant_params=self._params("1d"), pace=pace)
        spec = self.loop.plant.spec
        self.runtime = StationRuntime(self.loop, spec, period_s=self.period, realtime=False)
        lim = self.runtime.limits
        two_d = "2d" in lim.modes or plant == "lumped"
        faults = bool({"impulse_gain", "latency"} & set(params_model(plant).model_fields))
        self.script = day_runs(
            seed,
            reference_range=(lim.reference_min, lim.reference_max),
            two_d=two_d,
            faults=faults,
            params=script,
        )
        """the day's runs, drawn as they are played (a run lost early takes less time)"""
        self.rec = DayRecord()
        self._seq = 0
        self._day_base = 0.0
        self._last_pt = 0.0
        self.t = 0.0
        self._running = False  # the ball is in play and the operator has not ended it
        self._since_change = 0
        self._next_rss = 0.0
        self.wall = 0.0
        self.cpu = 0.0
        self._w0 = self._c0 = 0.0
        self._progress: Callable[[Soak], None] | None = None
        self._next_progress = 0.0
        self.done = False
        """the day is over (a summary before it is partial)"""
        """the process's CPU seconds for the day: on a shared machine the wall time is
        the load's, the CPU time the soak's own"""

    # ---- the plant and the clock ---------------------------------------------------
    def _params(self, mode: str) -> dict[str, Any]:
        name = plant_for_mode(self.plant, mode)
        base = dict(self.base)
        if name == "hexapod":
            base["ball"] = "tube" if mode == "1d" else "plate"
        return plant_params(name, self.world, base, self.seed)

    def _install(self, mode: str) -> None:
        """The world's plant for ``mode`` into the loop (at idle), as a mode switch does."""
        name = plant_for_mode(self.plant, mode)
        plant: Plant = make_plant(name, self._params(mode), lookahead=self.lookahead)
        loop = self.loop
        loop.plant.close()
        loop.plant = plant
        loop.estimator = estimator_for(plant.spec)
        loop.guard = SetpointGuard(plant.spec.limits, plant.spec.tick)
        loop.reset()

    def _tick(self, n: int = 1) -> None:
        for _ in range(n):
            self.runtime.tick_once()
        pt = self.runtime.snapshot().plant_time
        if pt < self._last_pt:  # the plant's clock restarted (a reset)
            self._day_base += self._last_pt
        self._last_pt = pt
        self.t = self._day_base + pt
        self._read_events()
        if self.t >= self._next_rss:
            rss = psutil.Process().memory_info().rss / 1e6
            self.rec.rss.append((self.t, rss))
            self._next_rss = self.t + RSS_EVERY_S

    def _until(self, t_end: float, stop: Callable[[], bool] = lambda: False) -> None:
        while self.t < t_end and not stop():
            self._tick(POLL_TICKS)
            if self._progress is not None and self.t >= self._next_progress:
                self._next_progress = self.t + PROGRESS_S
                self._progress(self)

    def _submit(self, req: Request) -> None:
        fut = self.runtime.submit(req)
        waited = 0
        while not fut.done():
            self._tick()
            waited += 1
            if waited > 100_000:
                raise RuntimeError(f"the station did not answer {req.action}")

    @property
    def state(self) -> StationState:
        return self.runtime.snapshot().state

    # ---- events ----------------------------------------------------------------------
    def _read_events(self) -> None:
        recs, self._seq = self.runtime.events_since(self._seq)
        for r in recs:
            self._take(r)

    def _take(self, r: dict[str, Any]) -> None:
        kind = r.get("kind")
        rec = self.rec
        if kind == "fault":
            rec.faults[str(r.get("code"))] += 1
        elif kind == "state" and self._running and r.get("to") in ("lost", "fault", "estop"):
            rec.losses.append((self.t, str(r.get("to"))))
            rec.streak = 0
            self._running = False
        elif kind == "apex" and self._running and r.get("apex") is not None:
            self._since_change += 1
            settled = self._since_change > SETTLE_SKIP
            rec.apexes.append((self.t, float(r["apex"]), float(r["reference"]), settled))
        elif kind == "bounceestimate" and self._running:
            rec.bounces += 1
            rec.streak += 1
            rec.longest_streak = max(rec.longest_streak, rec.streak)
            rec.saturated += bool(r.get("saturated"))
            e = r.get("e")
            gain = self.loop.bouncer.forward.gain
            rec.gains.append((self.t, gain, float(e) if e is not None else math.nan))
            rec.gain_errors.append(gain / self._true_gain() - 1.0)

    def _true_gain(self) -> float:
        """The plant's true impulse gain: the fault's where it is on, else 1 (the lumped
        models' impulses are exact up to the force sampling)."""
        known = params_model(plant_for_mode(self.plant, self._mode)).model_fields
        on = self.world.fault_params(frozenset(known))
        return float(on.get("impulse_gain", 1.0))

    # ---- one run -----------------------------------------------------------------------
    def _settings(self, run: Run, reference: float) -> OperatorSettings:
        return OperatorSettings(run.mode, run.drop_height, reference, 0.0)

    def _start(self, run: Run) -> None:
        if run.mode != self._mode:
            self.rec.events.append((self.t, f"mode {run.mode}"))
        if run.world != self.world or run.mode != self._mode:
            self._submit(Request(Action.SETTINGS, self._settings(run, run.reference)))
            if run.world != self.world:
                what = ("ball swap " if run.swapped else "") + " ".join(
                    f"{name} {'on' if name in run.world.faults else 'off'}" for name in run.toggled
                )
                self.rec.events.append((self.t, what.strip()))
            swap_only = run.mode == self._mode and run.world.faults == self.world.faults
            self.world, self._mode = run.world, run.mode
            swap = getattr(self.loop.plant, "swap_ball", None)
            if swap_only and swap is not None:
                swap(run.world.draw)  # the plant's own ball swap, between runs
            else:
                self._install(run.mode)
        self._submit(Request(Action.SETTINGS, self._settings(run, run.reference)))
        self._submit(Request(Action.ARM))
        self._submit(Request(Action.DROP))
        self.rec.runs += 1
        self._running = self.state is StationState.BOUNCING
        self._since_change = 0

    def _play(self, run: Run, t_end: float) -> None:
        t0 = self.t
        for dt, ref in run.changes:
            self._until(min(t0 + dt, t_end), lambda: not self._running)
            if not self._running or self.t >= t_end:
                break
            self._submit(Request(Action.SETTINGS, self._settings(run, ref)))
            self._since_change = 0
        self._until(min(t0 + run.length_s, t_end), lambda: not self._running)

    def _end(self, run: Run) -> None:
        if self._running:
            self._running = False
            action = Action.ESTOP if run.end == "estop" else Action.STOP
            self._submit(Request(action))
            if run.end == "estop":
                self.rec.events.append((self.t, "e-stop"))
        self._until(self.t + AFTER_END_S)
        if self.state is not StationState.IDLE:
            self._submit(Request(Action.RESET))
        for _ in range(100):
            if self.state is StationState.IDLE:
                return
            self._tick()
            if self.state in (StationState.FAULT, StationState.ESTOP):
                self._submit(Request(Action.RESET))
        raise RuntimeError(f"the station did not come back to idle (now {self.state})")

    def clocks(self) -> None:
        """Bring ``wall`` and ``cpu`` up to now (a partial summary reads them)."""
        self.wall = time.perf_counter() - self._w0
        self.cpu = time.process_time() - self._c0

    # ---- the day -----------------------------------------------------------------------
    def run(self, progress: Callable[[Soak], None] | None = None) -> dict[str, Any]:
        """Play the script until the day's simulated hours are done; the summary."""
        t_day = self.hours * 3600.0
        self._progress = progress
        self._w0, self._c0 = time.perf_counter(), time.process_time()
        self._tick()
        for run in self.script:
            if self.t >= t_day:
                break
            self._until(min(self.t + run.idle_s, t_day))
            if self.t >= t_day:
                break
            self._start(run)
            self._play(run, t_day)
            self._end(run)
            if progress is not None:
                progress(self)
        self.clocks()
        self.done = True
        self.runtime.close()
        return summary(self)


def _rss(rec: DayRecord) -> dict[str, float | None]:
    if not rec.rss:
        return {"start": None, "end": None, "slope_mb_per_h": None}
    t = np.array([p[0] for p in rec.rss]) / 3600.0
    m = np.array([p[1] for p in rec.rss])
    slope = float(np.polyfit(t, m, 1)[0]) if len(t) >= 3 and t[-1] > t[0] else None
    return {"start": float(m[0]), "end": float(m[-1]), "slope_mb_per_h": slope}


def _spread(v: list[float]) -> dict[str, float | int | None]:
    a = np.array([x for x in v if math.isfinite(x)])
    if not len(a):
        return {"n": 0, "p5": None, "p50": None, "p95": None, "min": None, "max": None}
    p5, p50, p95 = (float(x) for x in np.percentile(a, [5, 50, 95]))
    return {
        "n": len(a),
        "p5": p5,
        "p50": p50,
        "p95": p95,
        "min": float(a.min()),
        "max": float(a.max()),
    }


def summary(s: Soak) -> dict[str, Any]:
    """The day's figures (module docstring); the JSON of ``tflex soak``."""
    rec = s.rec
    settled = [(a, r) for _, a, r, ok in rec.apexes if ok]
    within = sum(1 for a, r in settled if abs(a - r) <= 0.05 * r)
    sim_h = s.t / 3600.0
    cal = s.loop.calibration
    return {
        "plant": s.plant,
        "seed": s.seed,
        "complete": s.done,
        "simulated_hours": sim_h,
        "bounces": rec.bounces,
        "runs": rec.runs,
        "unplanned_losses": len(rec.losses),
        "losses_by_state": dict(Counter(k for _, k in rec.losses)),
        "longest_streak": rec.longest_streak,
        "apex_within_5pct": within / len(settled) if settled else None,
        "settled_apexes": len(settled),
        "unsettled_apexes_left_out": len(rec.apexes) - len(settled),
        "saturated_bounces": rec.saturated,
        "faults": dict(sorted(rec.faults.items())),
        "impulse_gain": _spread([g for _, g, _ in rec.gains]),
        "impulse_gain_rel_error": _spread(rec.gain_errors),
        "cor_estimate": _spread([e for _, _, e in rec.gains]),
        "calibration_recoveries": cal.recoveries if cal is not None else None,
        "rss_mb": _rss(rec),
        "wall_seconds": s.wall,
        "simulated_hours_per_wall_hour": sim_h / (s.wall / 3600.0) if s.wall > 0 else None,
        "cpu_seconds": s.cpu,
        "simulated_hours_per_cpu_hour": sim_h / (s.cpu / 3600.0) if s.cpu > 0 else None,
    }
