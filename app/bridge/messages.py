"""What the bridge's datagrams say (protocol version 2, PROTOCOL.md): the message types,
the target's status bits and error codes, and one record a message. How they are laid
out in bytes is app.bridge.protocol's (which exports all of these too).
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag

import numpy as np
from numpy.typing import NDArray

from app.bridge.auth import NONCE_SIZE
from app.plant import FloatArray, PlantSpec, SensorKind

VERSION = 2


class MsgType(IntEnum):
    HELLO = 1
    SPEC = 2
    SAMPLE_BATCH = 3
    SETPOINT_HORIZON = 4
    HEARTBEAT = 5
    ENABLE = 6
    DISABLE = 7
    ESTOP = 8
    RESET = 9
    ERROR = 10
    DROP_BALL = 11
    BUSY = 12


class Status(IntFlag):
    """Target status bits (``status`` of a sample batch and of each sample)."""

    ENABLED = 1 << 0
    TRACKING = 1 << 1
    SETPOINT_TIMEOUT = 1 << 2
    RAMPING = 1 << 3
    AT_NEUTRAL = 1 << 4
    ESTOP = 1 << 5
    FAULT = 1 << 6
    SIMULATED = 1 << 7
    STARVED = 1 << 8
    OVERRUN = 1 << 9


class ErrorCode(IntEnum):
    SETPOINT_TIMEOUT = 1
    BAD_DATAGRAM = 2
    BAD_SETPOINT = 3
    LIMIT = 4
    ESTOP = 5
    NOT_SUPPORTED = 6
    PLANT = 7
    OVERRUN = 8
    VERSION = 9
    PEER = 10
    UNAUTHENTICATED = 11


ERROR_FAULT_CODES: dict[ErrorCode, str] = {
    ErrorCode.SETPOINT_TIMEOUT: "bridge.setpoint_timeout",
    ErrorCode.BAD_DATAGRAM: "bridge.target_rx",
    ErrorCode.BAD_SETPOINT: "bridge.bad_setpoint",
    ErrorCode.LIMIT: "limit.target",
    ErrorCode.ESTOP: "bridge.estop",
    ErrorCode.NOT_SUPPORTED: "bridge.unsupported",
    ErrorCode.PLANT: "bridge.plant",
    ErrorCode.OVERRUN: "bridge.target_overrun",
    ErrorCode.VERSION: "bridge.version",
    ErrorCode.PEER: "bridge.peer",
    ErrorCode.UNAUTHENTICATED: "link.unauthenticated",
}

SEVERITIES: tuple[str, ...] = ("info", "warning", "error", "estop")
SENSOR_KINDS: tuple[SensorKind, ...] = ("wrench", "joint")


# ---------------------------------------------------------------------------- errors


class ProtocolError(ValueError):
    """A datagram that is not a valid protocol-2 message (or a message that cannot be
    encoded). Subclasses name what is wrong."""


class BadMagicError(ProtocolError):
    pass


class WrongVersionError(ProtocolError):
    def __init__(self, version: int) -> None:
        super().__init__(f"protocol version {version}, this station speaks {VERSION}")
        self.version = version


class BadLengthError(ProtocolError):
    pass


class BadMACError(ProtocolError):
    """The MAC does not check out with the key tried: not from a holder of the key, or
    changed on the way."""


class UnknownTypeError(ProtocolError):
    pass


class BadPayloadError(ProtocolError):
    pass


# -------------------------------------------------------------------------- messages


@dataclass(frozen=True, slots=True)
class Hello:
    """Station -> target, the handshake's first datagram: "a session with this nonce",
    under the hello key (session 0)."""

    station_time: float
    nonce: bytes = bytes(NONCE_SIZE)


@dataclass(frozen=True, slots=True)
class Spec:
    """Target -> station, the reply to HELLO: what the target is (a PlantSpec)."""

    spec: PlantSpec
    boot: int
    target_time: float
    simulated: bool
    station_nonce: bytes = bytes(NONCE_SIZE)
    """The HELLO's nonce this SPEC answers."""
    target_nonce: bytes = bytes(NONCE_SIZE)
    """The target's fresh nonce; with the station's it makes the session's keys, under
    which this SPEC (in the header's new session) is authenticated."""


@dataclass(frozen=True, slots=True)
class SampleBatchMsg:
    """Target -> station: samples in time order, one row a sample."""

    target_time: float
    ack_time: float
    boot: int
    ack_seq: int
    cmd_ack: int
    status: int
    t: FloatArray  # (n,)
    q: FloatArray  # (n, 6)
    qd: FloatArray  # (n, 6)
    tau: FloatArray  # (n, 6)
    sample_status: NDArray[np.uint32]  # (n,)

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, slots=True)
class SetpointHorizonMsg:
    """Station -> target: time-tagged platform poses (one part of a horizon)."""

    station_time: float
    horizon_id: int
    part: int
    parts: int
    t: FloatArray  # (n,)
    pose: FloatArray  # (n, 6)
    twist: FloatArray | None = None  # (n, 6) or None

    def __len__(self) -> int:
        return int(self.t.shape[0])


@dataclass(frozen=True, slots=True)
class Heartbeat:
    sender_time: float
    state: int = 0


@dataclass(frozen=True, slots=True)
class Command:
    """ENABLE, DISABLE, ESTOP or RESET. ``cmd_id`` makes it idempotent: a target
    applies a command id once and acknowledges it in ``cmd_ack``."""

    kind: MsgType
    cmd_id: int
    station_time: float

    def __post_init__(self) -> None:
        if self.kind not in COMMAND_KINDS:
            raise BadPayloadError(f"{self.kind!r} is not a command")


@dataclass(frozen=True, slots=True)
class DropBall:
    """Station -> target, SIMULATION TARGETS ONLY: release the ball ``height`` (m)
    above the neutral platform at ``(x, y)``. A real target answers NOT_SUPPORTED."""

    cmd_id: int
    station_time: float
    height: float
    x: float = 0.0
    y: float = 0.0


@dataclass(frozen=True, slots=True)
class ErrorReport:
    """Target -> station: a condition the target reports (see ErrorCode)."""

    target_time: float
    code: ErrorCode
    severity: str
    fault_code: str
    message: str


@dataclass(frozen=True, slots=True)
class Busy:
    """Target -> station, under the hello key (session 0): the answer to a HELLO while
    the target serves another station (PROTOCOL.md, section 4)."""

    target_time: float
    station_nonce: bytes


Message = (
    Hello
    | Spec
    | Busy
    | SampleBatchMsg
    | SetpointHorizonMsg
    | Heartbeat
    | Command
    | DropBall
    | ErrorReport
)

COMMAND_KINDS = (MsgType.ENABLE, MsgType.DISABLE, MsgType.ESTOP, MsgType.RESET)
