"""The robot link against someone on the wire (issue 14): forged, replayed, reordered and
wrong-key datagrams with the peer's own source address change nothing.

Station and target talk through a relay that forwards every datagram untouched and
records it, as a switch port an attacker listens on; the attacker sends through the
relay's own sockets, so the station sees its datagrams come from the target's address
and the target sees them come from the station's. On the lockstep clock a run is the
same run every time, so "changes nothing" is checked exactly: the attacked run gives
the same samples, the same faults (less the warnings that report the attack) and the
same target state as a run without the attack. The decoders of both ends are fuzzed
with random and mutated datagrams: they never raise, and count each one they drop.
"""

from __future__ import annotations

import dataclasses
import socket
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from app.bridge import protocol as pr
from app.bridge.auth import DEVELOPMENT_KEY, BridgeKey, hello_keys, session_keys
from app.bridge.client import BridgeConfig, BridgeError, BridgePlant, connect
from app.bridge.kinematic import KinematicPlant
from app.bridge.lockstep import Lockstep
from app.bridge.relay import FaultRelay
from app.bridge.session import DROPS
from app.bridge.target import VirtualTarget
from app.plant import SetpointHorizon

WRONG = BridgeKey(bytes(range(100, 132)), "another booth's key")
REPORTS = {"link.unauthenticated", "bridge.version"}  # the warnings that report an attack
Attack = Callable[["Wire"], None]


@dataclass
class Wire:
    """The link under attack: the relay's recordings and its sockets."""

    world: Lockstep
    relay: FaultRelay
    bp: BridgePlant
    target: VirtualTarget

    def recorded(self, to: str) -> list[bytes]:
        assert self.relay.captured is not None
        return [d for direction, d in self.relay.captured if direction == to]

    def session(self) -> int:
        keys = self.bp._link.session.keys  # the session id travels in clear in every header
        assert keys is not None
        return keys.session


def _forged(msg: pr.Message, wire: Wire, key: bytes = WRONG.secret, seq: int = 10**6) -> bytes:
    return pr.encode(msg, seq, key, wire.session())


def _batch(z: float, boot: int, t: float = 1e3) -> pr.SampleBatchMsg:
    q = np.zeros((1, 6))
    q[0, 2] = z
    zero = np.zeros((1, 6))
    status = int(pr.Status.ENABLED | pr.Status.TRACKING)
    return pr.SampleBatchMsg(
        t, t, boot, 0, 0, status, np.array([t]), q, zero, zero, np.zeros(1, np.uint32)
    )


def _v1(data: bytes) -> bytes:
    """A datagram as protocol version 1 framed it (header, CRC-32)."""
    body = b"TFLX" + struct.pack("<HHII", 1, pr.MsgType.SAMPLE_BATCH, 1, len(data)) + data
    return body + struct.pack("<I", zlib.crc32(body))


def _to_station(wire: Wire) -> None:
    """Forgeries with the target's source address, each of which stopped the bouncing
    in protocol 1; a wrong version, a new boot id, an e-stop, a new session."""
    s, r = wire.session(), wire.relay
    r.inject("s", _v1(b"\0" * 200))
    r.inject("s", pr.encode(_batch(0.09, 0xBAD), 7, WRONG.secret, s, version=1))
    r.inject("s", _forged(_batch(0.09, 0xBAD), wire))
    estop = pr.ErrorReport(0.0, pr.ErrorCode.ESTOP, "estop", "bridge.estop", "forged")
    r.inject("s", _forged(estop, wire))
    r.inject("s", pr.encode(pr.Busy(0.0, bytes(16)), 0, hello_keys(WRONG)[1]))
    sk = session_keys(WRONG, bytes(16), bytes(16), 77)
    spec = pr.Spec(KinematicPlant().spec, 0xBAD, 0.0, True, bytes(16), bytes(16))
    r.inject("s", pr.encode(spec, 1, sk.to_station, 77))
    r.inject("s", b"\xff" * 64)


def _to_target(wire: Wire) -> None:
    """Forgeries with the station's source address: DISABLE, ESTOP, a setpoint far out,
    a handshake under another key."""
    r = wire.relay
    for kind in (pr.MsgType.DISABLE, pr.MsgType.ESTOP, pr.MsgType.RESET):
        r.inject("t", _forged(pr.Command(kind, 999, 0.0), wire))
    far = pr.SetpointHorizonMsg(0.0, 2**31, 0, 1, np.array([1e3]), np.full((1, 6), 0.04))
    r.inject("t", _forged(far, wire))
    r.inject("t", pr.encode(pr.Hello(0.0, bytes(16)), 0, hello_keys(WRONG)[0]))
    r.inject("t", b"TFLX" + b"\0" * 60)  # version 0
    r.inject("t", b"\xff" * 30)


def _replays(wire: Wire) -> None:
    """Recordings, both ways: old ones (a batch half a second old, the first commands,
    the HELLO), and the latest ones again in reverse order."""
    r = wire.relay
    to_s, to_t = wire.recorded("s"), wire.recorded("t")
    for d in (to_s[0], to_s[len(to_s) // 2], *reversed(to_s[-10:])):  # SPEC, old, recent
        r.inject("s", d)
    for d in (*to_t[:3], *reversed(to_t[-10:])):  # HELLO, confirmation, ENABLE, setpoints
        r.inject("t", d)


def _flood(wire: Wire) -> None:
    for k in range(40):
        wire.relay.inject("s", _forged(_batch(0.09, 0xBAD), wire, seq=2**40 + k))


ATTACKS: tuple[tuple[float, Attack], ...] = (
    (0.25, _to_station),
    (0.4, _to_target),
    (0.75, _replays),  # the batch of 0.25 s half a second later
    (0.9, _to_station),
    (1.0, _flood),
    (1.1, _replays),
)


@dataclass
class Outcome:
    t: np.ndarray
    z: np.ndarray
    faults: list[tuple[float, str, str]]
    station: tuple[object, ...]
    target: tuple[object, ...]
    drops_station: dict[str, int]
    drops_target: dict[str, int]
    reported: set[str]


def _run(attacks: tuple[tuple[float, Attack], ...], seconds: float = 1.5) -> Outcome:
    """The station moves the platform (a 1 Hz heave) for ``seconds`` through the
    recording relay; ``attacks`` are sent at their times."""
    world = Lockstep()
    target = VirtualTarget(KinematicPlant(), port=0, clock=world, boot=0x5EED).start()
    relay = FaultRelay(target.address, clock=world, record=True).start()
    bp = connect(relay.address, clock=world)
    wire = Wire(world, relay, bp, target)
    todo = list(attacks)
    ts, zs, faults = [], [], []
    try:
        while world.now() < seconds:
            while todo and world.now() >= todo[0][0]:
                todo.pop(0)[1](wire)
            b = bp.read()
            faults += [(round(world.now(), 6), f.code, f.severity) for f in b.faults]
            if len(b):
                ts.append(b.t)
                zs.append(b.q[:, 2])
                tt = b.t[-1] + 0.001 * np.arange(1, 40)
                pose = np.zeros((len(tt), 6))
                pose[:, 2] = 0.01 * np.sin(2 * np.pi * tt)
                bp.command(SetpointHorizon(tt, pose))
        s, ts_ = bp.stats(), target.stats()
        served = ts_.peer == relay._back.getsockname()  # the station, through the relay
    finally:
        bp.close()
        relay.stop()
        target.stop()
    return Outcome(
        np.concatenate(ts),
        np.concatenate(zs),
        [f for f in faults if f[1] not in REPORTS],
        (s.boot, s.restarts, s.target_status, s.samples_in, s.watchdog_trips, s.stale_samples),
        (
            served,
            ts_.status,
            ts_.setpoints_applied,
            ts_.setpoints_ignored,
            ts_.commands_applied,
            ts_.timeouts,
        ),
        {k: getattr(s, k) for k in DROPS},
        {k: getattr(ts_, k) for k in DROPS},
        {f[1] for f in faults} & REPORTS,
    )


def test_forged_replayed_reordered_and_wrong_key_datagrams_change_nothing() -> None:
    calm, attacked = _run(()), _run(ATTACKS)
    assert len(calm.t) > 1400 and np.ptp(calm.z) > 0.015  # the platform did move
    assert not calm.faults and not calm.reported
    assert np.array_equal(attacked.t, calm.t) and np.array_equal(attacked.z, calm.z)
    assert attacked.faults == calm.faults == []
    assert attacked.station == calm.station
    assert attacked.target == calm.target
    # ... and the attack did arrive, each datagram dropped and counted once: to the
    # station twice (2 old versions, 4 forgeries, 1 junk), 40 forgeries at once, twice the
    # replays (the SPEC and a batch from long ago, 10 recent ones again) and the SPECs
    # the target sent for the HELLO replayed to it; to the target its forgeries (4 and a
    # HELLO under another key, an old version, junk) and twice the replays (HELLO,
    # confirmation, ENABLE, 10 recent setpoints)
    st, tg = attacked.drops_station, attacked.drops_target
    assert st == {
        "garbage": 2,
        "wrong_version": 4,
        "unauthenticated": 2 * 4 + 40 + 2,
        "duplicates": 2 * 10,
        "replayed": 2 * 2,
        "foreign": 0,
    }
    assert tg == {
        "garbage": 1,
        "wrong_version": 1,
        "unauthenticated": 5,
        "duplicates": 2 * 10,
        "replayed": 2 * 2,
        "foreign": 0,
    }
    assert calm.drops_station == dict.fromkeys(DROPS, 0) == calm.drops_target
    assert attacked.reported == {"link.unauthenticated"}  # the flood, as a warning


def _read_all(world: Lockstep, sock: socket.socket) -> list[bytes]:
    """What was sent to ``sock`` so far (the lockstep counts it)."""
    h, p = sock.getsockname()[:2]
    addr = (str(h), int(p))
    sock.settimeout(world.grace)
    out = []
    while world.in_flight(addr):
        out.append(sock.recv(2048))
        world.received(addr)
    return out


def test_no_takeover_while_the_station_is_there() -> None:
    """Issue 14's takeover: a forged DISABLE with the station's address, then a HELLO
    from another host. The target keeps its station; the other host gets BUSY and no
    sample, even with the key, until the station disables the target itself."""
    world = Lockstep()
    target = VirtualTarget(KinematicPlant(), port=0, clock=world).start()
    relay = FaultRelay(target.address, clock=world, record=True).start()
    bp = connect(relay.address, clock=world)
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    intruder.bind(("127.0.0.1", 0))
    try:
        for _ in range(50):
            bp.read()
        station = target.stats().peer
        assert station == relay._back.getsockname()
        wire = Wire(world, relay, bp, target)
        relay.inject("t", _forged(pr.Command(pr.MsgType.DISABLE, 999, 0.0), wire))
        hello = wire.recorded("t")[0]  # the station's HELLO, recorded, from elsewhere
        for data in (hello, pr.encode(pr.Hello(0.0, bytes(16)), 0, hello_keys(WRONG)[0])):
            intruder.sendto(data, target.address)
            world.sent(target.address)
        # the station's own DISABLE, taken off the wire before it arrived and sent from
        # elsewhere first: its MAC checks out, its address does not
        sealed = bp._link.session.seal(pr.Command(pr.MsgType.DISABLE, 998, 0.0))
        assert sealed is not None
        for data in (sealed[1], *wire.recorded("t")[1:3]):  # and the confirmation, ENABLE
            intruder.sendto(data, target.address)
            world.sent(target.address)
        with pytest.raises(BridgeError, match="serves another station"):
            connect(target.address, clock=world, config=BridgeConfig(hello_timeout=0.3))
        for _ in range(50):
            assert not bp.read().faults
        st = target.stats()
        assert st.peer == station and st.status & pr.Status.ENABLED
        assert st.foreign == 2 + 3 and st.unauthenticated == 2 and st.commands_applied == 1
        got = [
            pr.decode(d, hello_keys(DEVELOPMENT_KEY)[1]).message for d in _read_all(world, intruder)
        ]
        assert len(got) == 1 and isinstance(got[0], pr.Busy)  # no SPEC, no sample
        bp.close()  # an authenticated DISABLE: now another station is served at once
        world.advance(0.0)  # (through the relay)
        second = connect(target.address, clock=world)
        try:
            world.advance(0.001)
            assert target.stats().peer == second.local_address
        finally:
            second.close()
    finally:
        intruder.close()
        relay.stop()
        target.stop()


# ------------------------------------------------------------------------- fuzzing


@st.composite
def _datagrams(draw: st.DrawFn, genuine: list[bytes]) -> bytes:
    """Random bytes, or a recorded datagram changed in at least one byte: bits flipped,
    cut, extended, a header field rewritten, two spliced."""
    if draw(st.booleans()):
        return draw(st.binary(max_size=1600))
    d = bytearray(draw(st.sampled_from(genuine)))
    how = draw(st.integers(0, 4))
    if how == 0:
        at = st.lists(st.integers(0, len(d) - 1), min_size=1, max_size=4, unique=True)
        for i in draw(at):
            d[i] ^= draw(st.integers(1, 255))
    elif how == 1:
        d = d[: draw(st.integers(0, len(d) - 1))]
    elif how == 2:
        d += draw(st.binary(min_size=1, max_size=64))
    elif how == 3:
        off, size = draw(st.sampled_from([(4, 2), (6, 2), (8, 4), (12, 4), (16, 8)]))
        new = draw(st.binary(min_size=size, max_size=size))
        if new == d[off : off + size]:
            new = bytes([new[0] ^ 1]) + new[1:]
        d[off : off + size] = new
    else:
        other = draw(st.sampled_from(genuine))
        cut = draw(st.integers(1, min(len(d), len(other)) - 1))
        d = d[:cut] + other[cut:]  # a recorded one again if both begin alike
    out = bytes(d)
    return out if out not in genuine else out + b"\0"


def _drops(bp: BridgePlant) -> dict[str, int]:
    """The station's counts of dropped datagrams, by reason."""
    c = dataclasses.asdict(bp._c)
    return {k: c[k] for k in DROPS}


def _station_state(bp: BridgePlant) -> tuple[object, ...]:
    w = bp._watch
    return (
        bp._link.session.keys,
        bp._link.session._rx.hi,
        bp._link.session._rx.mask,
        bp._boot,
        bp._target_time,
        bp._status,
        bp._last_t,
        len(bp._pending),
        tuple(bp._events),
        (w.want_enabled, w.seen_tracking),
        len(bp._commands),
        bp._target_spec,
        bp._last_sample,
    )


def _target_state(t: VirtualTarget) -> tuple[object, ...]:
    cur = t._sessions.current
    assert cur is not None
    return (
        cur,
        cur.address,
        cur.keys,
        cur.rx.hi,
        cur.rx.mask,
        cur.last_rx,
        cur.released,
        tuple(t._sessions._pending),
        t._peer,
        t._enabled,
        t._tracking,
        t._estop,
        t._timeout_latched,
        t._cmd_ack,
        t._last_hid,
        len(t._track),
        t._c["setpoints_applied"],
        t._c["commands_applied"],
    )


def _recorded_link() -> tuple[Wire, list[bytes], list[bytes]]:
    world = Lockstep()
    target = VirtualTarget(KinematicPlant(), port=0, clock=world).start()
    relay = FaultRelay(target.address, clock=world, record=True).start()
    bp = connect(relay.address, clock=world)
    wire = Wire(world, relay, bp, target)
    for _ in range(30):
        b = bp.read()
        if len(b):
            _hold(bp, float(b.t[-1]))
    return wire, wire.recorded("s"), wire.recorded("t")


def _hold(bp: BridgePlant, t: float) -> None:
    pose = np.zeros((2, 6))
    pose[:, 2] = 0.01
    bp.command(SetpointHorizon(np.array([t + 0.001, t + 0.01]), pose))


def test_the_station_decoder_never_raises_and_counts_what_it_drops() -> None:
    wire, to_station, _ = _recorded_link()
    bp = wire.bp
    try:
        before = _station_state(bp)

        @settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
        @given(data=_datagrams(to_station))
        def feed(data: bytes) -> None:
            counts = _drops(bp)
            bp._on_datagram(data, bp.target, 0)
            grew = {k: n - counts[k] for k, n in _drops(bp).items() if n != counts[k]}
            assert len(grew) == 1 and set(grew.values()) == {1}, grew
            assert _station_state(bp) == before

        feed()
    finally:
        bp.close()
        wire.relay.stop()
        wire.target.stop()


def test_the_target_decoder_never_raises_and_counts_what_it_drops() -> None:
    wire, _, to_target = _recorded_link()
    target = wire.target
    peer = target._sessions.current
    assert peer is not None
    try:
        before = _target_state(target)

        @settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
        @given(data=_datagrams(to_target))
        def feed(data: bytes) -> None:
            counts = {k: target._c[k] for k in (*DROPS, "handler_errors")}
            target._on_datagram(data, peer.address)
            grew = {k: target._c[k] - n for k, n in counts.items() if target._c[k] != n}
            assert len(grew) == 1 and set(grew.values()) == {1}, grew
            assert "handler_errors" not in grew
            assert _target_state(target) == before

        feed()
    finally:
        wire.bp.close()
        wire.relay.stop()
        target.stop()


def test_a_run_of_forgeries_at_the_target_is_reported_to_its_station_as_a_warning() -> None:
    """30 forged commands with the station's address: the target counts them, changes
    nothing, and tells its station (authenticated) of the run: a warning, no state."""
    world = Lockstep()
    target = VirtualTarget(KinematicPlant(), port=0, clock=world).start()
    relay = FaultRelay(target.address, clock=world, record=True).start()
    bp = connect(relay.address, clock=world)
    wire = Wire(world, relay, bp, target)
    try:
        for _ in range(30):
            b = bp.read()
            if len(b):
                _hold(bp, float(b.t[-1]))
        before = _target_state(target)
        for k in range(30):
            forged = pr.Command(pr.MsgType.ESTOP, 500 + k, 0.0)
            relay.inject("t", _forged(forged, wire, seq=2**40 + k))
        faults = []
        for _ in range(20):
            b = bp.read()
            faults += b.faults
            if len(b):
                _hold(bp, float(b.t[-1]))
        assert {(f.code, f.severity) for f in faults} == {("link.unauthenticated", "warning")}
        assert target.stats().unauthenticated == 30 and bp.stats().target_errors == 1
        after = _target_state(target)
        # the same session, peer and commands; only the station's setpoints went on
        same = (0, 1, 2, 6, 7, 8, 9, 10, 11, 12, 13, 17)
        assert [after[i] for i in same] == [before[i] for i in same]
        assert target.stats().status & pr.Status.ENABLED and not target._estop
    finally:
        bp.close()
        relay.stop()
        target.stop()
