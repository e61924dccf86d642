"""The station's settings: one pydantic-settings class, env prefix ``TFLEX_``, ``.env``."""

from __future__ import annotations

import os
import secrets
from pathlib import Path
from typing import Any, Literal

from pydantic import Field, SecretStr, field_validator, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from app.recording.live import RecordingPlan

PlantName = Literal["hexapod", "lumped", "bridge"]
MIN_PIN = 6
MAX_PIN = 32  # the login's limit
EXAMPLE_PIN = "change-me"  # deploy/station.env.example's placeholder


class StationSettings(BaseSettings):
    """Everything the booth can configure. Values come from the environment
    (``TFLEX_PORT=8000``) or a ``.env`` file; defaults are chosen for the booth PC."""

    model_config = SettingsConfigDict(env_prefix="TFLEX_", env_file=".env", extra="ignore")

    plant: PlantName = "hexapod"
    target: str | None = None
    """The robot's real-time target, HOST:PORT (plant ``bridge``)."""
    bridge_key: str | None = None
    """Path of the file holding the robot link's pre-shared key (``TFLEX_BRIDGE_KEY``;
    app/bridge/PROTOCOL.md, section 2). The key itself is never logged or printed.
    Unset: the simulator-only development key, which a real robot's target refuses
    and the station refuses for a target that is not a simulator."""
    host: str = "0.0.0.0"
    port: int = Field(8000, ge=0, le=65535)
    viser_port: int = Field(8080, ge=0, le=65535)
    viser_host: str | None = None
    """Where the 3D scene listens; unset, it follows ``host`` (and ``--host``)."""
    tls_cert: str | None = None
    """HTTPS: the station's certificate (PEM, e.g. from ``tflex cert``); with ``tls_key``.
    Served over TLS, the session cookie is ``Secure``."""
    tls_key: str | None = None
    forwarded_allow_ips: str = ""
    """Addresses of a reverse proxy in front of the station whose ``X-Forwarded-For``
    is believed (comma-separated). Empty: proxy headers are ignored, and a client's
    address is that of its connection (the PIN limits count by it)."""

    operator_pin: SecretStr | None = None
    """No default PIN exists: with none set, :meth:`resolved_pin` makes a random one
    (6 digits). A configured PIN has 6 to 32 characters."""
    session_ttl_s: float = Field(8 * 3600.0, gt=0)  # one booth day
    login_max_failures: int = Field(5, ge=1)  # wrong PINs allowed per window before 429
    login_window_s: float = Field(60.0, gt=0)
    login_station_max_failures: int = Field(10, ge=1, le=10)
    """Wrong PINs a minute for the whole station, whatever the addresses, before every
    new login is refused (429) for the rest of the minute."""
    max_body_bytes: int = Field(4096, ge=256, le=1_000_000)
    """Request bodies over this are refused (413) unread; the API's largest is ~100 B."""
    max_connections: int = Field(4096, ge=16, le=1_000_000)
    """Open HTTP connections; beyond, the oldest idle one (an operator's last) is closed
    for a new one. Capped by the file descriptors the process may open."""
    request_timeout_s: float = Field(10.0, gt=0, le=300)
    """A request's headers and body must arrive within this (slow senders are closed)."""
    keepalive_timeout_s: int = Field(5, ge=1, le=300)
    max_anonymous_requests: int = Field(32, ge=1, le=10_000)
    """Requests served at a time to clients with no operator session (beyond: 503);
    the operator's and the kiosk's are never limited."""

    loop_process: bool = True
    """Run the control loop in a process of its own (no GIL shared with the server)."""
    loop_period_s: float = Field(0.001, gt=0.0001, le=0.02)
    sim_batch_s: float = Field(0.01, ge=0.001, le=0.05)
    """The MuJoCo hexapod is stepped this much plant time per loop tick, in C, the 1 kHz
    samples handed over together (one sample a tick costs ~1.5 ms of Python here, more
    than the tick); the lumped plant and the robot run one sample a tick."""

    def period_for(self, plant: str) -> float:
        """The loop period for a plant: ``sim_batch_s`` for the hexapod simulator."""
        return self.sim_batch_s if plant == "hexapod" else self.loop_period_s

    realtime: bool = True
    """Ask for SCHED_FIFO for the loop thread (needs root or CAP_SYS_NICE)."""
    realtime_priority: int = Field(50, ge=1, le=99)
    cpu_idle_poll: bool = True
    """While the loop runs, keep the CPUs in their polling idle state (PM QoS 0 us on
    /dev/cpu_dma_latency, writable by root or the group the udev rule in deploy/ names):
    a halted CPU woke the loop late and ran it slower beside the kiosk browser. Applied
    only with ``realtime``; without the permission the OS's idle states stay."""

    @field_validator("operator_pin")
    @classmethod
    def _pin_long_enough(cls, pin: SecretStr | None) -> SecretStr | None:
        value = "" if pin is None else pin.get_secret_value()
        if not value:
            return None  # unset: a random 6-digit PIN is made at start
        if value == EXAMPLE_PIN:
            raise ValueError("is still the example's placeholder: set a PIN of your own")
        if not MIN_PIN <= len(value) <= MAX_PIN:
            raise ValueError(f"must have {MIN_PIN} to {MAX_PIN} characters, not {len(value)}")
        return pin

    @model_validator(mode="after")
    def _tls_files(self) -> StationSettings:
        if bool(self.tls_cert) != bool(self.tls_key):
            raise ValueError("tls_cert and tls_key go together: give both or neither")
        for name in ("tls_cert", "tls_key"):
            path = getattr(self, name)
            if path and not os.path.isfile(path):
                raise ValueError(f"{name}: no such file: {path}")
        return self

    @property
    def scene_host(self) -> str:
        """The 3D scene's listen address: ``viser_host`` if set on its own, else ``host``."""
        return self.viser_host if self.viser_host is not None else self.host

    @model_validator(mode="after")
    def _server_below_loop(self) -> StationSettings:
        if self.server_priority >= self.realtime_priority:
            raise ValueError(
                f"server_priority {self.server_priority} must be below the loop's "
                f"realtime_priority {self.realtime_priority}"
            )
        return self

    process_nice: int = Field(-5, ge=-20, le=19)
    """Niceness of the station's server process (API, telemetry, scene): ahead of the
    kiosk browser (Nice=10 in its unit) and other work on the booth PC. Lowering it needs
    CAP_SYS_NICE (the station unit grants it); without, the station runs at 0."""
    server_priority: int = Field(10, ge=0, le=98)
    """SCHED_FIFO priority of the server process's threads (API, telemetry, scene), below
    the loop's ``realtime_priority``; 0: normal scheduling at ``process_nice``. Measured
    with ``python -m benchmarks.station_loop`` beside the software-rendered kiosk: at niceness
    -5 the state waits up to 50 ms in the server at p99, at priority 10 about 11 ms.
    Applied only with ``realtime`` (same permission)."""
    telemetry_hz: float = Field(50.0, ge=20.0, le=100.0)  # 20 ms: half the latency budget
    telemetry_max_clients: int = Field(64, ge=1, le=10_000)
    """Telemetry clients at a time besides the kiosk and logged-in operators, who are
    always served (and served first)."""
    priority_clients: str = "127.0.0.1,::1"
    """Client addresses served first and never refused, besides a logged-in operator:
    the kiosk's browser on the booth PC (comma-separated)."""

    def priority_addresses(self) -> frozenset[str]:
        return frozenset(a.strip() for a in self.priority_clients.split(",") if a.strip())

    scene_hz: float = Field(30.0, ge=10.0, le=60.0)

    attract: bool = True
    """On the simulator, drop and bounce by itself after ``attract_idle_s`` idle."""
    attract_idle_s: float = Field(20.0, gt=0)
    attract_run_s: float = Field(45.0, gt=0)

    data_dir: Path | None = None
    """The station's data folder: its day log (``day.sqlite``) lives here; none, no day
    log (the booth sets ``TFLEX_DATA_DIR``, deploy/station.env.example)."""

    record_dir: Path | None = None
    """Where the flight recorder keeps its ring of recent hours and its black-box files
    (``tflex serve --record-dir``); none, no recording."""
    record_cap_mb: float = Field(4200.0, gt=1.0, le=1e7)
    """The ring's size cap; the oldest segments go first (black-box files are kept). The
    default holds about 4 h: a 1 kHz station records about 1040 MB an hour with the
    ring's LZ4 compression (3030 MB without), ``python -m benchmarks.recording_cost``."""

    def recording_plan(self) -> RecordingPlan | None:
        """The live recorder's plan, or None when the station does not record."""
        if self.record_dir is None:
            return None
        return RecordingPlan(self.record_dir, self.plant, int(self.record_cap_mb * 1e6))

    @classmethod
    def without_env_file(cls, **values: Any) -> StationSettings:
        """Settings from ``values`` and the environment, ignoring any ``.env`` file
        (tests and the benchmark must not pick up a booth's .env)."""
        return cls(_env_file=None, **values)  # type: ignore[call-arg]

    def resolved_pin(self) -> tuple[str, bool]:
        """The operator PIN and whether it was generated (then it must be printed)."""
        if self.operator_pin is not None and self.operator_pin.get_secret_value():
            return self.operator_pin.get_secret_value(), False
        return f"{secrets.randbelow(10**6):06d}", True

    def describe(self) -> str:
        """One line a setting, the PIN masked, for the start-up print."""
        lines = []
        for name, value in self.model_dump().items():
            shown = "(set)" if name == "operator_pin" and value else value
            lines.append(f"  {name:20s} {shown}")
        return "\n".join(lines)
