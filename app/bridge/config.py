"""The bridge plant's configuration: its timing (:class:`BridgeConfig`), its health
(:class:`BridgeStats`, for /api/status) and its parameters as the station and the
headless runs give them (:class:`BridgeParams`, ``make_bridge``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from pydantic import BaseModel, ConfigDict, Field, field_validator

if TYPE_CHECKING:
    from app.bridge.client import BridgePlant


@dataclass(frozen=True, slots=True)
class BridgeConfig:
    """Timing of the station's end of the bridge (s unless stated)."""

    watchdog: float = 0.02
    """No sample for this long: Fault ``bridge.watchdog`` (issue 6)."""
    read_timeout: float = 0.005
    """The longest a read blocks without samples (the loop stays responsive)."""
    hello_timeout: float = 2.0
    """How long ``connect`` waits for the target's SPEC."""
    hello_interval: float = 0.1
    heartbeat_interval: float = 0.1
    resend_interval: float = 0.01
    """Re-send the plan window this often: 5 chances within the target's 50 ms."""
    window: float = 0.06
    """Seconds of plan in each setpoint send, longer than the target's 50 ms setpoint
    timeout: a station that stalls (a long planning step, a collection pause) leaves the
    target a plan to follow until it either speaks again or is declared silent."""
    max_parts: int = 5
    """Datagrams per window at most (13 setpoints with twist, 25 without, each): 61
    setpoints at 1 ms spacing."""
    queue_max: int = 256
    """Samples held between two reads; beyond, the oldest go (counted: overflow)."""
    command_retry: float = 0.02
    reset_timeout: float = 0.5
    enable: bool = True
    """Send ENABLE at start, after a reset and after a target restart."""
    keepalive: bool = True
    """Re-send the plan window from a thread of its own too, so that a loop iteration
    that plans for tens of ms does not starve the target; only while the loop has read
    within ``loop_stall`` and samples arrive (no watchdog): a stalled or dead loop, or a
    robot the station cannot see, still trips the target's 50 ms and its ramp."""
    loop_stall: float = 0.15


DEFAULTS = BridgeConfig()
"""The one source of the bridge's defaults (:class:`BridgeParams` takes its own from it)."""


@dataclass(frozen=True, slots=True)
class BridgeStats:
    """The bridge's health, for /api/status (JSON-friendly: plain fields)."""

    target: str
    connected: bool
    boot: int | None
    target_status: int
    target_state: tuple[str, ...]
    datagrams_in: int
    samples_in: int
    batches_expected: int
    batches_lost: int
    loss: float
    duplicates: int
    reordered: int
    stale_samples: int
    """Samples not newer than the last delivered: the target's repeats, reordered."""
    samples_missing: int
    """Samples the loop never got (gaps in sample time): loss the repeats did not cover."""
    overflow: int
    garbage: int
    wrong_version: int
    unauthenticated: int
    """Datagrams from the target's address whose MAC did not check out (link.unauthenticated)."""
    replayed: int
    """Authentic datagrams older than the replay window."""
    foreign: int
    restarts: int
    watchdog_active: bool
    watchdog_trips: int
    last_sample_age: float | None
    latency: float | None
    """One-way latency estimate (s): half the round trip measured with the target's
    acknowledgement, less the target's hold time (NTP-style)."""
    rtt_min: float | None
    jitter: float
    """Interarrival jitter of sample batches (s), RFC 3550 sec. 6.4.1."""
    response_p50: float | None
    response_p99: float | None
    """Sample arrival (kernel timestamp) to the next setpoint's departure (s)."""
    response_count: int
    stall_max: float
    """The longest the station process went unscheduled (s), from the re-sending
    thread's wake-ups: a loaded machine, not the link."""
    setpoint_datagrams: int
    commands_sent: int
    target_errors: int
    last_error: str | None
    key: str
    """Which key the link uses (a key file or the development key) and its id, never
    the key."""


def parse_hostport(text: str, what: str = "target") -> tuple[str, int]:
    """``"HOST:PORT"`` -> ``(host, port)``, with an error naming what is wrong."""
    host, sep, port = str(text).strip().rpartition(":")
    if not sep or not host:
        raise ValueError(f"{what} {text!r}: expected HOST:PORT, e.g. 192.168.10.2:47600")
    if not port.isdigit() or not 0 <= int(port) < 65536:
        raise ValueError(f"{what} {text!r}: port must be a number in 0..65535")
    return host.strip("[]"), int(port)


class BridgeParams(BaseModel):
    """The bridge plant's parameters (``tflex serve --plant bridge --target HOST:PORT``)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    target: str = Field(description="the robot's real-time target, HOST:PORT")
    local: str | None = Field(
        default=None,
        description="local HOST:PORT to bind; unset: the interface that reaches the target",
    )
    key_file: str | None = Field(
        default=None,
        description="the link's pre-shared key file (unset: TFLEX_BRIDGE_KEY's, else the "
        "development key, which only a simulation target takes)",
    )
    watchdog: float = Field(
        default=DEFAULTS.watchdog, gt=0.0, le=1.0, description="s without a sample: a fault"
    )
    window: float = Field(
        default=DEFAULTS.window, gt=0.0, le=1.0, description="s of plan in each setpoint send"
    )
    hello_timeout: float = Field(
        default=DEFAULTS.hello_timeout, gt=0.0, le=60.0, description="s to wait for the SPEC"
    )

    @field_validator("target")
    @classmethod
    def _hostport(cls, v: str) -> str:
        parse_hostport(v)
        return v

    @field_validator("local")
    @classmethod
    def _local(cls, v: str | None) -> str | None:
        if v is not None and parse_hostport(v, "local")[0] in ("0.0.0.0", ""):
            raise ValueError(
                f"local {v!r}: bind the interface that reaches the target, not every one "
                "(leave it unset to find it)"
            )
        return v

    def plant(self) -> BridgePlant:
        from app.bridge.auth import load_key
        from app.bridge.client import connect

        cfg = BridgeConfig(
            watchdog=self.watchdog, window=self.window, hello_timeout=self.hello_timeout
        )
        local = None if self.local is None else parse_hostport(self.local, "local")
        return connect(parse_hostport(self.target), local, config=cfg, key=load_key(self.key_file))


def make_bridge(params: dict[str, Any]) -> BridgePlant:
    """The bridge plant from plain parameters (validated by :class:`BridgeParams`)."""
    return BridgeParams(**params).plant()
