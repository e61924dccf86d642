"""The bridge protocol, version 2: fixed little-endian binary datagrams over UDP, each
authenticated.

Specified in ``PROTOCOL.md`` beside this file; this module is its reference codec (what
the messages say is app.bridge.messages', exported here too). Every datagram is
``header | payload | mac``:

- header (24 bytes, ``<4sHHIIQ``): magic ``b"TFLX"``, protocol version, message type,
  payload length in bytes, session id (0 in the handshake's first datagrams), sequence
  number (per sender and session, from 1, +1 a datagram);
- payload: one fixed layout per message type (counted arrays have a fixed maximum);
- mac (16 bytes): HMAC-SHA256 of header and payload, truncated (app.bridge.auth).

:func:`parse_frame` reads the header (no key needed), :func:`decode_message` the payload
of a frame whose MAC checked out; :func:`decode` does both with a given key. None raises
anything but a :class:`ProtocolError` subclass, whatever the bytes; ``encode`` raises
:class:`BadPayloadError` for a message that does not fit. Who holds which key, and which
datagram a receiver accepts, is app.bridge.session's.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

import numpy as np

from app.bridge.auth import MAC_SIZE, NONCE_SIZE, mac, verify
from app.bridge.messages import (
    COMMAND_KINDS,
    ERROR_FAULT_CODES,
    SENSOR_KINDS,
    SEVERITIES,
    VERSION,
    BadLengthError,
    BadMACError,
    BadMagicError,
    BadPayloadError,
    Busy,
    Command,
    DropBall,
    ErrorCode,
    ErrorReport,
    Heartbeat,
    Hello,
    Message,
    MsgType,
    ProtocolError,
    SampleBatchMsg,
    SetpointHorizonMsg,
    Spec,
    Status,
    UnknownTypeError,
    WrongVersionError,
)
from app.plant import POSE_AXES, PlantSpec, PlatformLimits

__all__ = [
    "BATCH_S",
    "BUSY_S",
    "COMMAND_KINDS",
    "COMMAND_S",
    "DROP_S",
    "ERROR_FAULT_CODES",
    "ERROR_S",
    "FAULT_CODE_LEN",
    "HEADER",
    "HEARTBEAT_S",
    "HELLO_S",
    "MAGIC",
    "MAX_DATAGRAM",
    "MAX_PAYLOAD",
    "MAX_POINTS",
    "MAX_POINTS_TWIST",
    "MAX_SAMPLES",
    "MESSAGE_LEN",
    "NAME_LEN",
    "OVERHEAD",
    "POINT_DTYPE",
    "POINT_TWIST_DTYPE",
    "SAMPLE_DTYPE",
    "SENSOR_KINDS",
    "SETPOINT_S",
    "SEVERITIES",
    "SPEC_S",
    "VERSION",
    "BadLengthError",
    "BadMACError",
    "BadMagicError",
    "BadPayloadError",
    "Busy",
    "Command",
    "Datagram",
    "DropBall",
    "ErrorCode",
    "ErrorReport",
    "Frame",
    "Heartbeat",
    "Hello",
    "Message",
    "MsgType",
    "ProtocolError",
    "SampleBatchMsg",
    "SetpointHorizonMsg",
    "Spec",
    "Status",
    "UnknownTypeError",
    "WrongVersionError",
    "decode",
    "decode_message",
    "encode",
    "max_points",
    "parse_frame",
    "peek_version",
    "spec_nonces",
]

MAGIC = b"TFLX"
MAX_DATAGRAM = 1472
"""Bytes: an Ethernet MTU (1500) less the IPv4 (20) and UDP (8) headers, so that no
datagram is ever fragmented on the link to the target."""

HEADER = struct.Struct("<4sHHIIQ")
OVERHEAD = HEADER.size + MAC_SIZE
MAX_PAYLOAD = MAX_DATAGRAM - OVERHEAD


@dataclass(frozen=True, slots=True)
class Datagram:
    seq: int
    message: Message
    session: int = 0


@dataclass(frozen=True, slots=True)
class Frame:
    """A datagram's header read, its MAC not yet checked."""

    kind: int
    session: int
    seq: int
    body: memoryview
    """Header and payload: what the MAC covers."""
    payload: bytes
    tag: bytes


# --------------------------------------------------------------------------- layouts

HELLO_S = struct.Struct("<d16s")
SPEC_S = struct.Struct("<32sdBBBBI3ddddddddd16s16s")
BUSY_S = struct.Struct("<d16s")
BATCH_S = struct.Struct("<ddIIIIHHI")
SAMPLE_DTYPE = np.dtype(
    [
        ("t", "<f8"),
        ("q", "<f8", (6,)),
        ("qd", "<f8", (6,)),
        ("tau", "<f8", (6,)),
        ("status", "<u4"),
        ("reserved", "<u4"),
    ]
)
SETPOINT_S = struct.Struct("<dIHHHHI")
POINT_DTYPE = np.dtype([("t", "<f8"), ("pose", "<f8", (6,))])
POINT_TWIST_DTYPE = np.dtype([("t", "<f8"), ("pose", "<f8", (6,)), ("twist", "<f8", (6,))])
HEARTBEAT_S = struct.Struct("<dI4x")
COMMAND_S = struct.Struct("<I4xd")
DROP_S = struct.Struct("<I4xdddd")
ERROR_S = struct.Struct("<dHBB4x32s96s")

MAX_SAMPLES = (MAX_PAYLOAD - BATCH_S.size) // SAMPLE_DTYPE.itemsize
MAX_POINTS = (MAX_PAYLOAD - SETPOINT_S.size) // POINT_DTYPE.itemsize
MAX_POINTS_TWIST = (MAX_PAYLOAD - SETPOINT_S.size) // POINT_TWIST_DTYPE.itemsize
NAME_LEN = 32
FAULT_CODE_LEN = 32
MESSAGE_LEN = 96

_FLAG_TWIST = 1
_SPEC_DROP = 1
_SPEC_SIM = 2


def max_points(twist: bool) -> int:
    """Setpoints that fit one SETPOINT_HORIZON datagram."""
    return MAX_POINTS_TWIST if twist else MAX_POINTS


def _fixed_str(s: str, size: int) -> bytes:
    """UTF-8, truncated to ``size`` bytes at a character boundary, NUL-padded."""
    b = s.encode("utf-8")[:size]
    return b.decode("utf-8", "ignore").encode("utf-8").ljust(size, b"\0")


def _read_str(b: bytes, what: str) -> str:
    try:
        return b.split(b"\0", 1)[0].decode("utf-8")
    except UnicodeDecodeError as e:
        raise BadPayloadError(f"{what}: not UTF-8") from e


def _nan_none(v: float | None) -> float:
    return math.nan if v is None else float(v)


def _none_nan(v: float) -> float | None:
    return None if math.isnan(v) else v


def _nonce(n: bytes) -> bytes:
    if len(n) != NONCE_SIZE:
        raise BadPayloadError(f"a nonce of {len(n)} B, {NONCE_SIZE} B expected")
    return n


def _dof_mask(dofs: tuple[str, ...]) -> int:
    return sum(1 << POSE_AXES.index(a) for a in dofs)


def _mask_dofs(mask: int) -> tuple[str, ...]:
    return tuple(a for i, a in enumerate(POSE_AXES) if mask & (1 << i))


# --------------------------------------------------------------------------- encode


def encode(msg: Message, seq: int, key: bytes, session: int = 0, version: int = VERSION) -> bytes:
    """One datagram for ``msg`` with sequence number ``seq`` in session ``session``,
    authenticated with ``key``. ``version`` other than VERSION exists only for fault
    injection in tests."""
    mtype, payload = _encode_payload(msg)
    if len(payload) > MAX_PAYLOAD:
        raise BadPayloadError(f"{mtype.name}: payload {len(payload)} B > {MAX_PAYLOAD} B")
    if not (0 <= seq < 1 << 64 and 0 <= session < 1 << 32):
        raise BadPayloadError(f"sequence number {seq} or session {session} out of range")
    body = HEADER.pack(MAGIC, version, mtype, len(payload), session, seq) + payload
    return body + mac(key, body)


def _encode_payload(msg: Message) -> tuple[MsgType, bytes]:
    if isinstance(msg, SampleBatchMsg):
        return _encode_batch(msg)
    if isinstance(msg, SetpointHorizonMsg):
        return _encode_horizon(msg)
    if isinstance(msg, Hello):
        return MsgType.HELLO, HELLO_S.pack(msg.station_time, _nonce(msg.nonce))
    if isinstance(msg, Busy):
        return MsgType.BUSY, BUSY_S.pack(msg.target_time, _nonce(msg.station_nonce))
    if isinstance(msg, Heartbeat):
        return MsgType.HEARTBEAT, HEARTBEAT_S.pack(msg.sender_time, msg.state)
    if isinstance(msg, Command):
        return msg.kind, COMMAND_S.pack(msg.cmd_id & 0xFFFFFFFF, msg.station_time)
    if isinstance(msg, DropBall):
        p = DROP_S.pack(msg.cmd_id & 0xFFFFFFFF, msg.station_time, msg.height, msg.x, msg.y)
        return MsgType.DROP_BALL, p
    if isinstance(msg, ErrorReport):
        return _encode_error(msg)
    if isinstance(msg, Spec):
        return _encode_spec(msg)
    raise BadPayloadError(f"not a protocol message: {type(msg).__name__}")


def _encode_batch(msg: SampleBatchMsg) -> tuple[MsgType, bytes]:
    n = len(msg)
    if n > MAX_SAMPLES:
        raise BadPayloadError(f"SAMPLE_BATCH: {n} samples > {MAX_SAMPLES}")
    rows = np.zeros(n, SAMPLE_DTYPE)
    rows["t"] = msg.t
    rows["q"] = msg.q
    rows["qd"] = msg.qd
    rows["tau"] = msg.tau
    rows["status"] = msg.sample_status
    head = BATCH_S.pack(
        msg.target_time,
        msg.ack_time,
        msg.boot,
        msg.ack_seq & 0xFFFFFFFF,
        msg.cmd_ack & 0xFFFFFFFF,
        msg.status,
        n,
        0,
        0,
    )
    return MsgType.SAMPLE_BATCH, head + rows.tobytes()


def _encode_horizon(msg: SetpointHorizonMsg) -> tuple[MsgType, bytes]:
    n = len(msg)
    tw = msg.twist is not None
    if n < 1 or n > max_points(tw):
        raise BadPayloadError(f"SETPOINT_HORIZON: {n} points, allowed 1..{max_points(tw)}")
    if not 0 <= msg.part < msg.parts:
        raise BadPayloadError(f"SETPOINT_HORIZON: part {msg.part} of {msg.parts}")
    pts = np.empty((n, 13 if tw else 7))
    pts[:, 0] = msg.t
    pts[:, 1:7] = msg.pose
    if msg.twist is not None:
        pts[:, 7:13] = msg.twist
    head = SETPOINT_S.pack(
        msg.station_time,
        msg.horizon_id & 0xFFFFFFFF,
        msg.part,
        msg.parts,
        n,
        _FLAG_TWIST if tw else 0,
        0,
    )
    return MsgType.SETPOINT_HORIZON, head + pts.astype("<f8", copy=False).tobytes()


def _encode_error(msg: ErrorReport) -> tuple[MsgType, bytes]:
    p = ERROR_S.pack(
        msg.target_time,
        int(msg.code),
        SEVERITIES.index(msg.severity),
        0,
        _fixed_str(msg.fault_code, FAULT_CODE_LEN),
        _fixed_str(msg.message, MESSAGE_LEN),
    )
    return MsgType.ERROR, p


def _encode_spec(msg: Spec) -> tuple[MsgType, bytes]:
    s, lim = msg.spec, msg.spec.limits
    flags = (_SPEC_DROP if s.can_drop_ball else 0) | (_SPEC_SIM if msg.simulated else 0)
    p = SPEC_S.pack(
        _fixed_str(s.name, NAME_LEN),
        s.tick,
        SENSOR_KINDS.index(s.sensing),
        _dof_mask(s.dofs),
        flags,
        0,
        msg.boot,
        *lim.stroke,
        lim.tilt,
        lim.velocity,
        lim.acceleration,
        lim.angular_velocity,
        lim.angular_acceleration,
        _nan_none(lim.stroke_single),
        _nan_none(s.horizon),
        msg.target_time,
        _nonce(msg.station_nonce),
        _nonce(msg.target_nonce),
    )
    return MsgType.SPEC, p


# --------------------------------------------------------------------------- decode


def spec_nonces(payload: bytes) -> tuple[bytes, bytes] | None:
    """A SPEC payload's station and target nonces, read before its MAC is checked (the
    session keys that check it are made from them), or None for a payload of the wrong
    size."""
    if len(payload) != SPEC_S.size:
        return None
    return payload[-2 * NONCE_SIZE : -NONCE_SIZE], payload[-NONCE_SIZE:]


def peek_version(data: bytes) -> int | None:
    """The version field of a datagram that carries the magic, else None."""
    if len(data) >= HEADER.size and data[:4] == MAGIC:
        return int(struct.unpack_from("<H", data, 4)[0])
    return None


def parse_frame(data: bytes) -> Frame:
    """A datagram's header, checked in this order: length >= 40, magic, version, the
    declared length. Its MAC is the receiver's to check (with the key the session
    names), then its payload (:func:`decode_message`)."""
    size = len(data)
    if size < OVERHEAD:
        raise BadLengthError(f"datagram of {size} B, shorter than header and MAC ({OVERHEAD} B)")
    magic, version, mtype, length, session, seq = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise BadMagicError(f"magic {bytes(magic)!r}, expected {MAGIC!r}")
    if version != VERSION:
        raise WrongVersionError(version)
    if size != OVERHEAD + length:
        raise BadLengthError(f"datagram of {size} B, header declares {length} B of payload")
    end = size - MAC_SIZE
    view = memoryview(data)
    return Frame(mtype, session, seq, view[:end], bytes(view[HEADER.size : end]), bytes(view[end:]))


def decode_message(frame: Frame) -> Message:
    """The message of a frame whose MAC checked out: its type, then its payload."""
    try:
        kind = MsgType(frame.kind)
    except ValueError:
        raise UnknownTypeError(f"message type {frame.kind}") from None
    return _decode_payload(kind, frame.payload)


def decode(data: bytes, key: bytes) -> Datagram:
    """Parse one datagram and check its MAC with ``key`` (tests, tools: the ends use
    app.bridge.session, which knows which key a datagram must carry)."""
    fr = parse_frame(data)
    if not verify(key, fr.body, fr.tag):
        raise BadMACError(f"MAC mismatch in a {len(data)} B datagram")
    return Datagram(fr.seq, decode_message(fr), fr.session)


def _need(kind: MsgType, payload: bytes, size: int) -> None:
    if len(payload) != size:
        raise BadLengthError(f"{kind.name}: payload {len(payload)} B, expected {size} B")


def _finite(kind: MsgType, *values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise BadPayloadError(f"{kind.name}: non-finite value")


def _decode_payload(kind: MsgType, p: bytes) -> Message:
    if kind is MsgType.SAMPLE_BATCH:
        return _decode_batch(kind, p)
    if kind is MsgType.SETPOINT_HORIZON:
        return _decode_horizon(kind, p)
    if kind is MsgType.HELLO:
        _need(kind, p, HELLO_S.size)
        t0, nonce = HELLO_S.unpack(p)
        _finite(kind, t0)
        return Hello(t0, nonce)
    if kind is MsgType.BUSY:
        _need(kind, p, BUSY_S.size)
        t0, nonce = BUSY_S.unpack(p)
        _finite(kind, t0)
        return Busy(t0, nonce)
    if kind is MsgType.HEARTBEAT:
        _need(kind, p, HEARTBEAT_S.size)
        t0, state = HEARTBEAT_S.unpack(p)
        _finite(kind, t0)
        return Heartbeat(t0, state)
    if kind in COMMAND_KINDS:
        _need(kind, p, COMMAND_S.size)
        cid, t0 = COMMAND_S.unpack(p)
        _finite(kind, t0)
        return Command(kind, cid, t0)
    if kind is MsgType.DROP_BALL:
        _need(kind, p, DROP_S.size)
        cid, t0, h, x, y = DROP_S.unpack(p)
        _finite(kind, t0, h, x, y)
        return DropBall(cid, t0, h, x, y)
    if kind is MsgType.ERROR:
        return _decode_error(kind, p)
    if kind is MsgType.SPEC:
        return _decode_spec(kind, p)
    raise UnknownTypeError(f"message type {kind}")  # pragma: no cover - every type handled


def _decode_batch(kind: MsgType, p: bytes) -> SampleBatchMsg:
    if len(p) < BATCH_S.size:
        raise BadLengthError(f"SAMPLE_BATCH: payload {len(p)} B < {BATCH_S.size} B")
    tt, at, boot, ack, cmd, status, n, _, _ = BATCH_S.unpack_from(p)
    if n > MAX_SAMPLES:
        raise BadPayloadError(f"SAMPLE_BATCH: {n} samples > {MAX_SAMPLES}")
    _need(kind, p, BATCH_S.size + n * SAMPLE_DTYPE.itemsize)
    _finite(kind, tt, at)
    # one copy of the rows, 20 float64 a sample: t, q(6), qd(6), tau(6), status word
    cols = np.frombuffer(p, "<f8", n * 20, BATCH_S.size).reshape(n, 20).astype(np.float64)
    vals = cols[:, :19]
    if not np.isfinite(vals).all():
        raise BadPayloadError("SAMPLE_BATCH: non-finite sample")
    t, q, qd, tau = vals[:, 0], vals[:, 1:7], vals[:, 7:13], vals[:, 13:19]
    if n > 1 and not (t[1:] > t[:-1]).all():
        raise BadPayloadError("SAMPLE_BATCH: sample times must strictly increase")
    st = np.frombuffer(p, "<u4", n * 40, BATCH_S.size).reshape(n, 40)[:, 38].astype(np.uint32)
    return SampleBatchMsg(tt, at, boot, ack, cmd, status, t, q, qd, tau, st)


def _decode_horizon(kind: MsgType, p: bytes) -> SetpointHorizonMsg:
    if len(p) < SETPOINT_S.size:
        raise BadLengthError(f"SETPOINT_HORIZON: payload {len(p)} B < {SETPOINT_S.size} B")
    st_, hid, part, parts, n, flags, _ = SETPOINT_S.unpack_from(p)
    tw = bool(flags & _FLAG_TWIST)
    dt = POINT_TWIST_DTYPE if tw else POINT_DTYPE
    if not 1 <= n <= max_points(tw):
        raise BadPayloadError(f"SETPOINT_HORIZON: {n} points, allowed 1..{max_points(tw)}")
    if not 0 <= part < parts:
        raise BadPayloadError(f"SETPOINT_HORIZON: part {part} of {parts}")
    _need(kind, p, SETPOINT_S.size + n * dt.itemsize)
    _finite(kind, st_)
    rows = np.frombuffer(p, dt, n, SETPOINT_S.size)
    t, pose = rows["t"].copy(), rows["pose"].copy()
    twist = rows["twist"].copy() if tw else None
    ok = np.isfinite(t).all() and np.isfinite(pose).all()
    if not ok or (twist is not None and not np.isfinite(twist).all()):
        raise BadPayloadError("SETPOINT_HORIZON: non-finite setpoint")
    if n > 1 and not (t[1:] > t[:-1]).all():
        raise BadPayloadError("SETPOINT_HORIZON: setpoint times must strictly increase")
    return SetpointHorizonMsg(st_, hid, part, parts, t, pose, twist)


def _decode_error(kind: MsgType, p: bytes) -> ErrorReport:
    _need(kind, p, ERROR_S.size)
    tt, code, sev, _, fc, text = ERROR_S.unpack(p)
    _finite(kind, tt)
    try:
        ecode = ErrorCode(code)
    except ValueError:
        raise BadPayloadError(f"ERROR: unknown error code {code}") from None
    if sev >= len(SEVERITIES):
        raise BadPayloadError(f"ERROR: unknown severity {sev}")
    return ErrorReport(
        tt, ecode, SEVERITIES[sev], _read_str(fc, "ERROR fault code"), _read_str(text, "ERROR")
    )


def _decode_spec(kind: MsgType, p: bytes) -> Spec:
    _need(kind, p, SPEC_S.size)
    name, tick, sensing, dmask, flags, _, boot, *f, n_s, n_t = SPEC_S.unpack(p)
    sx, sy, sz, tilt, vel, acc, ang_vel, ang_acc, single, horizon, tt = f
    _finite(kind, tick, sx, sy, sz, tilt, vel, acc, tt)
    if not (ang_vel > 0 and ang_acc > 0):  # (inf: no such limit; NaN fails)
        raise BadPayloadError("SPEC: rotation limits must be positive (inf: none)")
    if sensing >= len(SENSOR_KINDS):
        raise BadPayloadError(f"SPEC: unknown sensing {sensing}")
    if not 0 < dmask < 64:
        raise BadPayloadError(f"SPEC: dof mask {dmask:#x}")
    if not (tick > 0 and min(sx, sy, sz, tilt, vel, acc) >= 0):
        raise BadPayloadError("SPEC: tick and limits must be positive")
    spec = PlantSpec(
        name=_read_str(name, "SPEC name"),
        tick=tick,
        sensing=SENSOR_KINDS[sensing],
        limits=PlatformLimits((sx, sy, sz), tilt, vel, acc, _none_nan(single), ang_vel, ang_acc),
        dofs=_mask_dofs(dmask),
        can_drop_ball=bool(flags & _SPEC_DROP),
        lookahead=False,
        horizon=_none_nan(horizon),
    )
    return Spec(spec, boot, tt, bool(flags & _SPEC_SIM), n_s, n_t)
