"""The bridge protocol's codec and the setpoint bookkeeping (no sockets)."""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from app.bridge import protocol as pr
from app.bridge.track import SetpointTrack, neutral_ramp, ramp_duration, window_rows
from app.plant import PlantSpec, PlatformLimits, SetpointHorizon

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
u32 = st.integers(0, 2**32 - 1)
u64 = st.integers(0, 2**64 - 1)
nonces = st.binary(min_size=16, max_size=16)
KEY = hashlib.sha256(b"a test key").digest()


def _increasing(draw: st.DrawFn, n: int) -> np.ndarray:
    t0 = draw(st.floats(-1e3, 1e3))
    steps = draw(hnp.arrays(np.float64, n, elements=st.floats(1e-4, 1.0)))
    return np.asarray(t0 + np.cumsum(steps), dtype=np.float64)


@st.composite
def sample_batches(draw: st.DrawFn) -> pr.SampleBatchMsg:
    n = draw(st.integers(0, pr.MAX_SAMPLES))
    arr = hnp.arrays(np.float64, (n, 6), elements=finite)
    return pr.SampleBatchMsg(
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
def horizons(draw: st.DrawFn) -> pr.SetpointHorizonMsg:
    twist = draw(st.booleans())
    n = draw(st.integers(1, pr.max_points(twist)))
    parts = draw(st.integers(1, 8))
    arr = hnp.arrays(np.float64, (n, 6), elements=finite)
    return pr.SetpointHorizonMsg(
        draw(finite),
        draw(u32),
        draw(st.integers(0, parts - 1)),
        parts,
        _increasing(draw, n),
        draw(arr),
        draw(arr) if twist else None,
    )


def _specs() -> st.SearchStrategy[pr.Spec]:
    pos = st.floats(0.0, 10.0)
    rot = st.floats(1e-3, 1e4) | st.just(math.inf)  # rotation limits: inf for none
    return st.builds(
        lambda name, tick, sensing, dofs, drop, lim, single, hor, boot, tt, sim, ns, nt: pr.Spec(
            PlantSpec(
                name,
                tick,
                sensing,
                PlatformLimits(lim[:3], lim[3], lim[4], lim[5], single, lim[6], lim[7]),
                dofs,
                drop,
                False,
                hor,
            ),
            boot,
            tt,
            sim,
            ns,
            nt,
        ),
        st.text(st.characters(codec="utf-8", exclude_characters="\0"), max_size=8),
        st.floats(1e-5, 1.0),
        st.sampled_from(pr.SENSOR_KINDS),
        st.sampled_from([("z",), ("x", "y", "z"), ("x", "y", "z", "rx", "ry", "rz")]),
        st.booleans(),
        st.tuples(pos, pos, pos, pos, pos, pos, rot, rot),
        st.none() | pos,
        st.none() | st.floats(0.001, 10.0),
        u32,
        finite,
        st.booleans(),
        nonces,
        nonces,
    )


def _small_messages() -> st.SearchStrategy[pr.Message]:
    cmd_kinds = st.sampled_from(
        [pr.MsgType.ENABLE, pr.MsgType.DISABLE, pr.MsgType.ESTOP, pr.MsgType.RESET]
    )
    return st.one_of(
        st.builds(pr.Hello, finite, nonces),
        st.builds(pr.Busy, finite, nonces),
        st.builds(pr.Heartbeat, finite, u32),
        st.builds(pr.Command, cmd_kinds, u32, finite),
        st.builds(pr.DropBall, u32, finite, finite, finite, finite),
        st.builds(
            pr.ErrorReport,
            finite,
            st.sampled_from(list(pr.ErrorCode)),
            st.sampled_from(pr.SEVERITIES),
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
@given(msg=st.one_of(sample_batches(), horizons(), _small_messages()), seq=u64, session=u32)
def test_round_trip(msg: pr.Message, seq: int, session: int) -> None:
    data = pr.encode(msg, seq, KEY, session)
    assert len(data) <= pr.MAX_DATAGRAM
    dg = pr.decode(data, KEY)
    assert dg.seq == seq and dg.session == session
    assert type(dg.message) is type(msg)
    for name in msg.__slots__:
        assert _same(getattr(dg.message, name), getattr(msg, name)), name


def test_fixed_strings_truncate_at_a_character_boundary() -> None:
    long = "é" * 40  # 80 bytes of UTF-8
    r = pr.ErrorReport(0.0, pr.ErrorCode.PLANT, "error", "x" * 40, long)
    m = pr.decode(pr.encode(r, 1, KEY), KEY).message
    assert isinstance(m, pr.ErrorReport)
    assert m.fault_code == "x" * pr.FAULT_CODE_LEN
    assert m.message == long  # 80 B fit the 96 B field
    r2 = pr.ErrorReport(0.0, pr.ErrorCode.PLANT, "error", "", "é" * 60)
    m2 = pr.decode(pr.encode(r2, 1, KEY), KEY).message
    assert isinstance(m2, pr.ErrorReport) and m2.message == "é" * 48


def test_wire_layout_of_a_heartbeat() -> None:
    """The header and trailer as PROTOCOL.md writes them, byte by byte."""
    data = pr.encode(pr.Heartbeat(1.5, 7), 0x0102030405060708, KEY, 0xA1B2C3D4)
    payload = struct.pack("<d", 1.5) + (7).to_bytes(4, "little") + b"\0" * 4
    head = (
        b"TFLX"
        + b"\x02\x00"  # version
        + b"\x05\x00"  # type
        + b"\x10\x00\x00\x00"  # payload length
        + b"\xd4\xc3\xb2\xa1"  # session
        + b"\x08\x07\x06\x05\x04\x03\x02\x01"  # sequence number
    )
    body = head + payload
    assert data == body + hmac.new(KEY, body, "sha256").digest()[:16]


def test_largest_messages_fit_one_unfragmented_datagram() -> None:
    z = np.zeros((pr.MAX_SAMPLES, 6))
    t = np.arange(pr.MAX_SAMPLES, dtype=float)
    b = pr.SampleBatchMsg(0, 0, 1, 0, 0, 0, t, z, z, z, np.zeros(pr.MAX_SAMPLES, np.uint32))
    assert len(pr.encode(b, 0, KEY)) <= pr.MAX_DATAGRAM
    for tw, n in ((False, pr.MAX_POINTS), (True, pr.MAX_POINTS_TWIST)):
        z = np.zeros((n, 6))
        h = pr.SetpointHorizonMsg(0, 1, 0, 1, np.arange(n, dtype=float), z, z if tw else None)
        assert len(pr.encode(h, 0, KEY)) <= pr.MAX_DATAGRAM
    assert (pr.MAX_SAMPLES, pr.MAX_POINTS, pr.MAX_POINTS_TWIST) == (8, 25, 13)


def test_encode_refuses_what_does_not_fit() -> None:
    n = pr.MAX_SAMPLES + 1
    z = np.zeros((n, 6))
    b = pr.SampleBatchMsg(
        0, 0, 1, 0, 0, 0, np.arange(n, dtype=float), z, z, z, np.zeros(n, np.uint32)
    )
    with pytest.raises(pr.BadPayloadError, match="samples"):
        pr.encode(b, 0, KEY)
    with pytest.raises(pr.BadPayloadError, match="points"):
        pr.encode(pr.SetpointHorizonMsg(0, 1, 0, 1, np.zeros(0), np.zeros((0, 6))), 0, KEY)
    with pytest.raises(pr.BadPayloadError, match="part"):
        pr.encode(pr.SetpointHorizonMsg(0, 1, 2, 2, np.zeros(1), np.zeros((1, 6))), 0, KEY)
    with pytest.raises(pr.BadPayloadError, match="nonce"):
        pr.encode(pr.Hello(0.0, b"short"), 0, KEY)
    with pytest.raises(pr.BadPayloadError, match="out of range"):
        pr.encode(pr.Heartbeat(0.0), 2**64, KEY)
    with pytest.raises(pr.BadPayloadError, match="not a command"):
        pr.Command(pr.MsgType.HELLO, 1, 0.0)


def _reseal(body: bytes) -> bytes:
    """A datagram with a valid MAC over ``body`` (header and payload)."""
    return body + hmac.new(KEY, body, "sha256").digest()[:16]


def _good() -> bytes:
    return pr.encode(pr.Hello(2.0, bytes(range(16))), 9, KEY)


def test_each_decode_error_names_what_is_wrong() -> None:
    good = _good()
    with pytest.raises(pr.BadLengthError, match="shorter than header"):
        pr.decode(good[:30], KEY)
    with pytest.raises(pr.BadMagicError, match="magic"):
        pr.decode(b"XFLX" + good[4:], KEY)
    other = _reseal(good[:4] + struct.pack("<H", 1) + good[6:-16])
    with pytest.raises(pr.WrongVersionError, match="version 1") as e:
        pr.decode(other, KEY)
    assert e.value.version == 1
    with pytest.raises(pr.BadLengthError, match="declares"):
        pr.decode(good[:-17] + good[-16:], KEY)
    with pytest.raises(pr.BadLengthError, match="declares"):
        pr.decode(good + b"\0", KEY)
    with pytest.raises(pr.BadMACError, match="MAC"):
        pr.decode(good[:-1] + bytes([good[-1] ^ 1]), KEY)
    with pytest.raises(pr.BadMACError, match="MAC"):
        pr.decode(good, hashlib.sha256(b"another key").digest())
    unknown = _reseal(good[:6] + struct.pack("<H", 99) + good[8:-16])
    with pytest.raises(pr.UnknownTypeError, match="99"):
        pr.decode(unknown, KEY)
    # a payload of the wrong size for its type, the MAC right
    short = pr.HEADER.pack(pr.MAGIC, pr.VERSION, pr.MsgType.HELLO, 4, 0, 1) + b"\0" * 4
    with pytest.raises(pr.BadLengthError, match="HELLO"):
        pr.decode(_reseal(short), KEY)
    # a sample batch whose times go back, and one that claims too many samples
    z = np.zeros((2, 6))
    bad_t = pr.SampleBatchMsg(
        0, 0, 1, 0, 0, 0, np.array([1.0, 2.0]), z, z, z, np.zeros(2, np.uint32)
    )
    raw = bytearray(pr.encode(bad_t, 1, KEY)[:-16])
    struct.pack_into("<d", raw, pr.HEADER.size + pr.BATCH_S.size, 3.0)
    with pytest.raises(pr.BadPayloadError, match="strictly increase"):
        pr.decode(_reseal(bytes(raw)), KEY)
    struct.pack_into("<H", raw, pr.HEADER.size + 32, 200)  # n
    with pytest.raises(pr.BadPayloadError, match="200 samples"):
        pr.decode(_reseal(bytes(raw)), KEY)
    nan = pr.encode(pr.DropBall(1, 0.0, 0.5), 1, KEY)[:-16]
    nan = nan[: pr.HEADER.size + 16] + struct.pack("<d", math.nan) + nan[pr.HEADER.size + 24 :]
    with pytest.raises(pr.BadPayloadError, match="non-finite"):
        pr.decode(_reseal(nan), KEY)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=2000))
def test_random_bytes_raise_only_protocol_errors(data: bytes) -> None:
    with contextlib.suppress(pr.ProtocolError):
        pr.decode(data, KEY)
    with contextlib.suppress(pr.ProtocolError):  # and what a receiver reads before the MAC
        pr.decode_message(pr.parse_frame(data))


@settings(max_examples=300, deadline=None)
@given(
    msg=st.one_of(sample_batches(), horizons()), pos=st.integers(0, 10_000), bit=st.integers(0, 7)
)
def test_any_flipped_bit_is_caught(msg: pr.Message, pos: int, bit: int) -> None:
    data = bytearray(pr.encode(msg, 5, KEY))
    i = pos % len(data)
    data[i] ^= 1 << bit
    with pytest.raises(pr.ProtocolError):
        pr.decode(bytes(data), KEY)


@settings(max_examples=200, deadline=None)
@given(msg=st.one_of(sample_batches(), horizons()), cut=st.integers(1, 2000))
def test_truncated_or_padded_datagrams_are_bad_length(msg: pr.Message, cut: int) -> None:
    data = pr.encode(msg, 5, KEY)
    with pytest.raises(pr.BadLengthError):
        pr.decode(data[: max(0, len(data) - cut)], KEY)
    with pytest.raises(pr.BadLengthError):
        pr.decode(data + b"\0" * (cut % 7 + 1), KEY)


# ---------------------------------------------------------------- setpoint track


def _linear(t: np.ndarray, pose: np.ndarray, tq: float) -> np.ndarray:
    """The plant contract's interpolation, written independently: hold at both ends."""
    return np.array([np.interp(tq, t, pose[:, a]) for a in range(6)])


def test_replace_keeps_earlier_setpoints_and_drops_later_ones() -> None:
    tr = SetpointTrack()
    t1 = np.arange(10, dtype=np.float64) * 0.01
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
    t: np.ndarray = np.cumsum(rng.uniform(0.001, 0.01, n)).astype(np.float64)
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
