"""The virtual target's configuration and its statistics (app.bridge.target)."""

from __future__ import annotations

from dataclasses import dataclass

from app.bridge.protocol import MAX_SAMPLES
from app.bridge.session import PEER_SILENCE


@dataclass(frozen=True, slots=True)
class TargetConfig:
    """Timing and reactions of the virtual target."""

    setpoint_timeout: float = 0.05
    """s without a setpoint while tracking before the ramp to neutral (issue 6), once
    the plan the target holds has run out."""
    plan_grace: float = 0.01
    """s the target holds the last setpoint of a plan that ran out (STARVED) before its
    setpoint watchdog counts the plan as gone."""
    plan_hold_max: float = 0.1
    """s without a setpoint after which the target ramps to neutral whatever plan it
    still holds: a station that sent a long plan and went silent is not followed blind."""
    ramp_fraction: float = 0.25
    """Share of the velocity and acceleration limits a ramp to neutral may use: a
    controlled stop, gentle on the flexures (chosen; the thesis is silent)."""
    ramp_min_time: float = 0.3
    """s, the shortest ramp to neutral (chosen: visibly smooth at the booth)."""
    peer_silence: float = PEER_SILENCE
    """s a station must be silent (the target's peer watchdog) before another may take
    the target over, unless it disabled the target first."""
    error_interval: float = 0.1
    """s between two reports of the same error code (rate limit)."""
    max_catchup: int = MAX_SAMPLES
    """Ticks read in one go after a late wake-up; further behind, the target skips
    ahead (counted as an overrun and flagged in the batch)."""
    enabled_at_start: bool = False
    realtime_priority: int | None = None
    """SCHED_FIFO priority for the serving thread (1..99) where permitted, as a real
    target's servo task has; None: the normal scheduler."""
    repeat_batches: int = 2
    """Each batch repeats the new samples of this many previous batches (up to 8 samples
    in all): with independent loss p a sample is lost with p**3 (5 % loss: 1.3e-4), for
    320 B more per datagram at one sample a tick."""


@dataclass(frozen=True, slots=True)
class TargetStats:
    boot: int
    peer: tuple[str, int] | None
    status: int
    ticks: int
    overruns: int
    datagrams_in: int
    datagrams_out: int
    garbage: int
    wrong_version: int
    unauthenticated: int
    duplicates: int
    replayed: int
    foreign: int
    setpoints_applied: int
    setpoints_ignored: int
    setpoints_late: int
    commands_applied: int
    timeouts: int
    handler_errors: int


_STATE_FIELDS = ("boot", "peer", "status")
