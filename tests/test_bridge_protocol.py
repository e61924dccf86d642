"""The bridge protocol's codec and the setpoint bookkeeping (no sockets)."""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from app.bridge import protocol as P
from app.bridge.track import SetpointTrack, neutral_ramp, ramp_duration, window_rows
from app.plant import PlantSpec, PlatformLimits, SetpointHorizon

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
u32 = st.integers(0, 2**32 - 1)


def _increasing(draw: st.DrawFn, n: int) -> np.ndarray:
    t0 = draw(st.floats(-1e3, 1e3))
    steps = draw(hnp.arrays(np.float64, n, elements=st.floats(1e-4, 1.0)))
    return np.asarray(t0 + np.cumsum(steps), dtype=np.float64)


@st.composite
def sample_batches(draw: st.DrawFn) -> P.SampleBatchMsg:
    n = draw(st.integers(0, P.MAX_SAMPLES))
    arr = hnp.arrays(np.float64, (n, 6), elements=finite)
    return P.SampleBatchMsg(
        draw(finite),
        draw(finite),
        draw(u32),
        draw(u32),
        draw(u32),
        draw(u32),
        _increasing(draw, n),
        draw(arr),
        draw(arr),
        draw(arr),
        draw(hnp.arrays(np.uint32, n, elements=u32)),
    )


@st.composite
def horizons(draw: st.DrawFn) -> P.SetpointHorizonMsg:
    twist = draw(st.booleans())
    n = draw(st.integers(1, P.max_points(twist)))
    parts = draw(st.integers(1, 8))
    arr = hnp.arrays(np.float64, (n, 6), elements=finite)
    return P.SetpointHorizonMsg(
        draw(finite),
        draw(u32),
        draw(st.integers(0, parts - 1)),
        parts,
        _increasing(draw, n),
        draw(arr),
        draw(arr) if twist else None,
    )


def _specs() -> st.SearchStrategy[P.Spec]:
    pos = st.floats(0.0, 10.0)
    return st.builds(
        lambda name, tick, sensing, dofs, drop, lim, single, hor, boot, tt, sim: P.Spec(
            PlantSpec(
                name,
                tick,
                sensing,
                PlatformLimits(lim[:3], lim[3], lim[4], lim[5], single),
                dofs,
                drop,
                False,
                hor,
            ),
            boot,
            tt,
            sim,
        ),
        st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=8),
        st.floats(1e-5, 1.0),
        st.sampled_from(P.SENSINGS),
        st.sampled_from([("z",), ("x", "y", "z"), ("x", "y", "z", "rx", "ry", "rz")]),
        st.booleans(),
        st.tuples(pos, pos, pos, pos, pos, pos),
        st.none() | pos,
        st.none() | st.floats(0.001, 10.0),
        u32,
        finite,
        st.booleans(),
    )


def _small_messages() -> st.SearchStrategy[P.Message]:
    cmd_kinds = st.sampled_from(
        [P.MsgType.ENABLE, P.MsgType.DISABLE, P.MsgType.ESTOP, P.MsgType.RESET]
    )
    return st.one_of(
        st.builds(P.Hello, finite),
        st.builds(P.Heartbeat, finite, u32),
        st.builds(P.Command, cmd_kinds, u32, finite),
        st.builds(P.DropBall, u32, finite, finite, finite, finite),
        st.builds(
            P.ErrorReport,
            finite,
            st.sampled_from(list(P.ErrorCode)),
            st.sampled_from(P.SEVERITIES),
            st.text(st.characters(codec="ascii", exclude_characters="\0"), max_size=32),
            st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=30),
        ),
        _specs(),
    )


def _same(a: object, b: object) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return np.array_equal(np.asarray(a), np.asarray(b))
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b


@settings(max_examples=150, deadline=None)
@given(msg=st.one_of(sample_batches(), horizons(), _small_messages()), seq=u32)
def test_round_trip(msg: P.Message, seq: int) -> None:
    data = P.encode(msg, seq)
    assert len(data) <= P.MAX_DATAGRAM
    dg = P.decode(data)
    assert dg.seq == seq
    assert type(dg.message) is type(msg)
    for name in msg.__slots__:  # type: ignore[union-attr]
        assert _same(getattr(dg.message, name), getattr(msg, name)), name


def test_fixed_strings_truncate_at_a_character_boundary() -> None:
    long = "é" * 40  # 80 bytes of UTF-8
    r = P.ErrorReport(0.0, P.ErrorCode.PLANT, "error", "x" * 40, long)
    m = P.decode(P.encode(r, 1)).message
    assert isinstance(m, P.ErrorReport)
    assert m.fault_code == "x" * P.FAULT_CODE_LEN
    assert m.message == long  # 80 B fit the 96 B field
    r2 = P.ErrorReport(0.0, P.ErrorCode.PLANT, "error", "", "é" * 60)
    m2 = P.decode(P.encode(r2, 1)).message
    assert isinstance(m2, P.ErrorReport) and m2.message == "é" * 48


def test_wire_layout_of_a_heartbeat() -> None:
    """The header and trailer as PROTOCOL.md writes them, byte by byte."""
    data = P.encode(P.Heartbeat(1.5, 7), 0x01020304)
    payload = struct.pack("<d", 1.5) + (7).to_bytes(4, "little") + b"\0" * 4
    head = b"TFLX" + b"\x01\x00" + b"\x05\x00" + b"\x04\x03\x02\x01" + b"\x10\x00\x00\x00"
    body = head + payload
    assert data == body + zlib.crc32(body).to_bytes(4, "little")
    assert zlib.crc32(b"123456789") == 0xCBF43926  # the CRC-32 check value in PROTOCOL.md


def test_largest_messages_fit_one_unfragmented_datagram() -> None:
    z = np.zeros((P.MAX_SAMPLES, 6))
    t = np.arange(P.MAX_SAMPLES, dtype=float)
    b = P.SampleBatchMsg(0, 0, 1, 0, 0, 0, t, z, z, z, np.zeros(P.MAX_SAMPLES, np.uint32))
    assert len(P.encode(b, 0)) <= P.MAX_DATAGRAM
    for tw, n in ((False, P.MAX_POINTS), (True, P.MAX_POINTS_TWIST)):
        z = np.zeros((n, 6))
        h = P.SetpointHorizonMsg(0, 1, 0, 1, np.arange(n, dtype=float), z, z if tw else None)
        assert len(P.encode(h, 0)) <= P.MAX_DATAGRAM
    assert (P.MAX_SAMPLES, P.MAX_POINTS, P.MAX_POINTS_TWIST) == (8, 25, 13)


def test_encode_refuses_what_does_not_fit() -> None:
    n = P.MAX_SAMPLES + 1
    z = np.zeros((n, 6))
    b = P.SampleBatchMsg(0, 0, 1, 0, 0, 0, np.arange(n, dtype=float), z, z, z, np.zeros(n))
    with pytest.raises(P.BadPayloadError, match="samples"):
        P.encode(b, 0)
    with pytest.raises(P.BadPayloadError, match="points"):
        P.encode(P.SetpointHorizonMsg(0, 1, 0, 1, np.zeros(0), np.zeros((0, 6))), 0)
    with pytest.raises(P.BadPayloadError, match="part"):
        P.encode(P.SetpointHorizonMsg(0, 1, 2, 2, np.zeros(1), np.zeros((1, 6))), 0)
    with pytest.raises(P.BadPayloadError, match="not a command"):
        P.Command(P.MsgType.HELLO, 1, 0.0)


def _reseal(body: bytes) -> bytes:
    """A datagram with a valid CRC over ``body`` (header and payload)."""
    return body + P.CRC.pack(zlib.crc32(body))


def _good() -> bytes:
    return P.encode(P.Hello(2.0), 9)


def test_each_decode_error_names_what_is_wrong() -> None:
    good = _good()
    with pytest.raises(P.BadLengthError, match="shorter than header"):
        P.decode(good[:10])
    with pytest.raises(P.BadMagicError, match="magic"):
        P.decode(b"XFLX" + good[4:])
    other = _reseal(good[:4] + struct.pack("<H", 2) + good[6:-4])
    with pytest.raises(P.WrongVersionError, match="version 2") as e:
        P.decode(other)
    assert e.value.version == 2
    with pytest.raises(P.BadLengthError, match="declares"):
        P.decode(good[:-5] + good[-4:])
    with pytest.raises(P.BadLengthError, match="declares"):
        P.decode(good + b"\0")
    with pytest.raises(P.BadCRCError, match="CRC"):
        P.decode(good[:-1] + bytes([good[-1] ^ 1]))
    unknown = _reseal(good[:6] + struct.pack("<H", 99) + good[8:-4])
    with pytest.raises(P.UnknownTypeError, match="99"):
        P.decode(unknown)
    # a payload of the wrong size for its type, the CRC right
    short = P.HEADER.pack(P.MAGIC, P.VERSION, P.MsgType.HELLO, 1, 4) + b"\0" * 4
    with pytest.raises(P.BadLengthError, match="HELLO"):
        P.decode(_reseal(short))
    # a sample batch whose times go back, and one that claims too many samples
    z = np.zeros((2, 6))
    bad_t = P.SampleBatchMsg(0, 0, 1, 0, 0, 0, np.array([1.0, 2.0]), z, z, z, np.zeros(2))
    raw = bytearray(P.encode(bad_t, 1)[:-4])
    struct.pack_into("<d", raw, P.HEADER.size + P.BATCH_S.size, 3.0)
    with pytest.raises(P.BadPayloadError, match="strictly increase"):
        P.decode(_reseal(bytes(raw)))
    struct.pack_into("<H", raw, P.HEADER.size + 32, 200)  # n
    with pytest.raises(P.BadPayloadError, match="200 samples"):
        P.decode(_reseal(bytes(raw)))
    nan = P.encode(P.DropBall(1, 0.0, 0.5), 1)[:-4]
    nan = nan[: P.HEADER.size + 16] + struct.pack("<d", math.nan) + nan[P.HEADER.size + 24 :]
    with pytest.raises(P.BadPayloadError, match="non-finite"):
        P.decode(_reseal(nan))


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=2000))
def test_random_bytes_raise_only_protocol_errors(data: bytes) -> None:
    try:
        P.decode(data)
    except P.ProtocolError:
        pass


@settings(max_examples=300, deadline=None)
@given(
    msg=st.one_of(sample_batches(), horizons()), pos=st.integers(0, 10_000), bit=st.integers(0, 7)
)
def test_any_flipped_bit_is_caught(msg: P.Message, pos: int, bit: int) -> None:
    data = bytearray(P.encode(msg, 5))
    i = pos % len(data)
    data[i] ^= 1 << bit
    with pytest.raises(P.ProtocolError):
        P.decode(bytes(data))


@settings(max_examples=200, deadline=None)
@given(msg=st.one_of(sample_batches(), horizons()), cut=st.integers(1, 2000))
def test_truncated_or_padded_datagrams_are_bad_length(msg: P.Message, cut: int) -> None:
    data = P.encode(msg, 5)
    with pytest.raises(P.BadLengthError):
        P.decode(data[: max(0, len(data) - cut)])
    with pytest.raises(P.BadLengthError):
        P.decode(data + b"\0" * (cut % 7 + 1))


# ---------------------------------------------------------------- setpoint track


def _linear(t: np.ndarray, pose: np.ndarray, tq: float) -> np.ndarray:
    """The plant contract's interpolation, written independently: hold at both ends."""
    return np.array([np.interp(tq, t, pose[:, a]) for a in range(6)])


def test_replace_keeps_earlier_setpoints_and_drops_later_ones() -> None:
    tr = SetpointTrack()
    t1 = np.arange(10) * 0.01
    p1 = np.zeros((10, 6))
    p1[:, 2] = t1
    tr.replace(SetpointHorizon(t1, p1))
    t2 = np.array([0.045, 0.05])
    p2 = np.zeros((2, 6))
    p2[:, 2] = [-1.0, -2.0]
    tr.replace(SetpointHorizon(t2, p2))
    assert np.allclose(tr.t, [0.0, 0.01, 0.02, 0.03, 0.04, 0.045, 0.05])
    assert tr.at(0.035)[2] == pytest.approx(0.035)
    assert tr.at(0.0425)[2] == pytest.approx(0.5 * (0.04 - 1.0))
    assert tr.at(9.0)[2] == -2.0  # the last pose holds
    tr.prune(0.047)
    assert np.allclose(tr.t, [0.045, 0.05])


@settings(max_examples=100, deadline=None)
@given(
    n=st.integers(1, 60),
    seed=st.integers(0, 2**31),
    frac=st.floats(0.0, 1.2),
    mx=st.integers(1, 70),
    twist=st.booleans(),
)
def test_window_reproduces_the_track(n: int, seed: int, frac: float, mx: int, twist: bool) -> None:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.001, 0.01, n))
    pose = rng.normal(size=(n, 6))
    tw = rng.normal(size=(n, 6))
    tr = SetpointTrack()
    tr.replace(SetpointHorizon(t, pose, tw if twist else np.zeros((0, 6))))
    t_from = t[0] - 0.01 + frac * (t[-1] - t[0] + 0.02)
    h = tr.window(t_from, mx)
    assert 1 <= len(h) <= mx
    assert h.t[0] == t_from
    assert (len(h.twist) > 0) == twist
    # within the window the linear interpolation of the window equals the track's
    for tq in np.linspace(t_from, h.t[-1], 17):
        assert np.allclose(_linear(h.t, h.pose, tq), _linear(t, pose, tq))
    rows = window_rows(t, pose, tw if twist else None, t_from, mx)
    assert np.array_equal(rows[:, 0], h.t)
    assert np.allclose(rows[:, 1:7], h.pose)


@settings(max_examples=60, deadline=None)
@given(
    pose0=hnp.arrays(np.float64, 6, elements=st.floats(-0.1, 0.1)),
    fraction=st.floats(0.05, 1.0),
)
def test_neutral_ramp_is_smooth_and_within_the_limits(pose0: np.ndarray, fraction: float) -> None:
    lim = PlatformLimits((0.05, 0.05, 0.05), 0.2, 1.0, 20.0, 0.1)
    tick = 0.001
    r = neutral_ramp(2.0, pose0, tick, lim, fraction, 0.3)
    assert r.t[0] == 2.0 and np.allclose(r.pose[0], pose0)
    assert np.all(r.pose[-1] == 0.0)
    assert r.t[-1] - r.t[0] >= 0.3 - tick
    v = np.diff(r.pose[:, :3], axis=0) / tick
    a = np.diff(v, axis=0) / tick
    # finite differences of the ramp, against the limits share (1 % for discretisation)
    assert np.max(np.abs(v), initial=0.0) <= fraction * lim.velocity * 1.01 + 1e-9
    assert np.max(np.abs(a), initial=0.0) <= fraction * lim.acceleration * 1.02 + 1e-6
    # it starts and ends at rest: the twist sent with it
    assert np.allclose(r.twist[0], 0.0) and np.allclose(r.twist[-1], 0.0, atol=1e-12)
    assert ramp_duration(np.zeros(6), lim, fraction, 0.3) == 0.3
