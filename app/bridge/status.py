"""What the target's status bits mean to the station (pure: no clock, no I/O).

The target reports its state in every sample batch (PROTOCOL.md, status bits). The
station must never show a state its robot is not in (design.md), so the bits are read
on every batch and turned into faults at once:

- SETPOINT_TIMEOUT, ESTOP, FAULT: latched conditions of the target itself;
- not ENABLED although the station enabled it (ENABLE acknowledged, no DISABLE, ESTOP
  or RESET asked since): the target stopped on its own (its panel, a drive, its own
  supervision) and ramps to neutral: ``bridge.disabled``;
- not TRACKING although it tracked the station's setpoints since that ENABLE: it no
  longer follows them: ``bridge.not_tracking``.

The last two are errors: the station goes to ``fault`` with the batch that shows them,
instead of showing ``bouncing`` until the ball is lost.
"""

from __future__ import annotations

from app.bridge.protocol import MsgType, Status
from app.plant import Fault


class StatusWatch:
    """The station's expectation of the target, against the target's status bits."""

    def __init__(self) -> None:
        self._enable_id: int | None = None
        self.want_enabled = False
        """ENABLE acknowledged and nothing asked since that takes it back."""
        self.seen_tracking = False
        """The target reported TRACKING since that ENABLE."""

    def commanded(self, kind: MsgType, cmd_id: int) -> None:
        """The station queued command ``kind`` with ``cmd_id``."""
        if kind is MsgType.ENABLE:
            self._enable_id = cmd_id
            return
        self.forget()  # DISABLE, ESTOP, RESET: the station itself takes the robot back

    def acknowledged(self, cmd_id: int) -> None:
        """The target applied command ``cmd_id`` (its ``cmd_ack``)."""
        if cmd_id and cmd_id == self._enable_id:
            self.want_enabled = True
            self._enable_id = None

    def forget(self) -> None:
        """No expectation (a DISABLE, ESTOP or RESET asked; a restarted target)."""
        self._enable_id = None
        self.want_enabled = False
        self.seen_tracking = False

    def observe(self, status: int) -> None:
        """A new batch's status (in order: a reordered batch is old news)."""
        if self.want_enabled and status & Status.TRACKING:
            self.seen_tracking = True

    def faults(self, status: int) -> list[Fault]:
        """The faults the status shows now."""
        s = status
        out: list[Fault] = []
        if s & Status.SETPOINT_TIMEOUT:
            out.append(
                Fault(
                    "bridge.setpoint_timeout",
                    "the target heard no setpoint for 50 ms and ramps to neutral; reset",
                )
            )
        if s & Status.ESTOP:
            out.append(Fault("bridge.estop", "the target is in e-stop; reset", "estop"))
        if s & Status.FAULT:
            out.append(Fault("bridge.target_fault", "the target reports a fault"))
        if not self.want_enabled or s & (Status.SETPOINT_TIMEOUT | Status.ESTOP):
            return out  # nothing expected, or the reason is already named
        if not s & Status.ENABLED:
            out.append(
                Fault(
                    "bridge.disabled",
                    "the target reports it is disabled (stopped on its own) and ramps to "
                    "neutral; reset",
                    "error",
                )
            )
        elif self.seen_tracking and not s & Status.TRACKING:
            out.append(
                Fault(
                    "bridge.not_tracking",
                    "the target no longer follows the station's setpoints; reset",
                    "error",
                )
            )
        return out
