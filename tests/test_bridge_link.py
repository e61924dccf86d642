"""The bridge over loopback UDP: client, virtual target and fault relay.

The target serves the ideal kinematic platform (app.bridge.kinematic): what the client
reads is exactly what it commanded, so every fault shows up as a clean difference. The
tests run on one simulated clock (app.bridge.lockstep): real sockets and datagrams, the
target's plant read one tick at a time while the station waits, so an outcome never
depends on the machine's load; two tests run the same on the real clock, the target
serving from a thread of its own.
"""

from __future__ import annotations

import itertools
import socket
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from app.bridge import protocol as pr
from app.bridge.auth import DEVELOPMENT_KEY, BridgeKey, hello_keys
from app.bridge.client import BridgeConfig, BridgePlant, connect
from app.bridge.clock import Address
from app.bridge.kinematic import KinematicPlant
from app.bridge.lockstep import Lockstep
from app.bridge.relay import FaultRelay, LinkFaults, RelayConfig
from app.bridge.session import Dropped, StationSession
from app.bridge.target import TargetConfig, VirtualTarget
from app.plant import Plant, SampleBatch, SetpointHorizon


@pytest.fixture
def world() -> Lockstep:
    return Lockstep()


@pytest.fixture
def target(world: Lockstep) -> Iterator[VirtualTarget]:
    t = VirtualTarget(KinematicPlant(), port=0, clock=world).start()
    yield t
    t.stop()


@pytest.fixture
def real_target() -> Iterator[VirtualTarget]:
    t = VirtualTarget(KinematicPlant(), port=0).start()
    yield t
    t.stop()


class Raw:
    """A bare UDP socket on loopback that speaks to the target on the lockstep clock."""

    def __init__(self, world: Lockstep) -> None:
        self.world = world
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        h, p = self.sock.getsockname()[:2]
        self.address: Address = (str(h), int(p))

    def send(self, data: bytes, to: Address) -> None:
        self.sock.sendto(data, to)
        self.world.sent(to)

    def recv_all(self) -> list[bytes]:
        """What the target sent here so far."""
        out = []
        self.sock.settimeout(self.world.grace)
        while self.world.in_flight(self.address):
            out.append(self.sock.recv(2048))
            self.world.received(self.address)
        return out

    def close(self) -> None:
        self.sock.close()


class RawStation(Raw):
    """A bare station speaking protocol 2 by hand (a session of app.bridge.session)."""

    def __init__(self, world: Lockstep, key: BridgeKey = DEVELOPMENT_KEY) -> None:
        super().__init__(world)
        self.session = StationSession(key)

    def connect(self, target: Address) -> pr.Spec:
        """HELLO, the SPEC, and the confirmation: a session."""
        self.send(self.session.hello(0.0), target)
        self.world.advance(0.0)  # the target reads it and answers
        specs = [m for m in self.messages() if isinstance(m, pr.Spec)]
        assert len(specs) == 1
        self.send_msg(pr.Heartbeat(0.0), target)  # confirms the session
        return specs[0]

    def send_msg(self, msg: pr.Message, to: Address) -> None:
        sealed = self.session.seal(msg)
        assert sealed is not None
        self.send(sealed[1], to)

    def messages(self) -> list[pr.Message]:
        out = []
        for data in self.recv_all():
            got = self.session.open(data)
            assert not isinstance(got, Dropped), got
            out.append(got.message)
        return out


def _hold(bp: BridgePlant, z: float) -> None:
    """Command a constant height from the next tick on."""
    t0 = max(bp._last_t, 0.0) + bp.spec.tick
    pose = np.zeros((2, 6))
    pose[:, 2] = z
    bp.command(SetpointHorizon(np.array([t0, t0 + 0.01]), pose))


def _pump(bp: BridgePlant, seconds: float, z: float | None = None) -> list[SampleBatch]:
    """Read for ``seconds`` (the plant's clock), commanding height ``z`` after each batch."""
    out = []
    end = bp._clock.now() + seconds
    while bp._clock.now() < end:
        b = bp.read()
        out.append(b)
        if z is not None and len(b):
            _hold(bp, z)
    return out


def _until(
    bp: BridgePlant,
    done: Callable[[list[SampleBatch]], bool],
    z: float | None = None,
    timeout: float = 5.0,
) -> list[SampleBatch]:
    """Read (commanding ``z``) until ``done(batches)``, for at most ``timeout`` s."""
    out: list[SampleBatch] = []
    end = bp._clock.now() + timeout
    while bp._clock.now() < end:
        out += _pump(bp, 0.01, z)
        if done(out):
            return out
    raise AssertionError(f"condition not met within {timeout} s: {bp.stats()}")


def _last_z(batches: list[SampleBatch]) -> float | None:
    full = [b for b in batches if len(b)]
    return float(full[-1].q[-1, 2]) if full else None


def _at(z: float) -> Callable[[list[SampleBatch]], bool]:
    return lambda bs: (v := _last_z(bs)) is not None and abs(v - z) < 1e-9


def _wait(cond: Callable[[], bool], timeout: float = 5.0) -> None:
    """On the real clock: wait for ``cond`` (a thread's doing), for at most ``timeout``."""
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"condition not met within {timeout} s")
        time.sleep(0.005)


def _codes(batches: list[SampleBatch]) -> set[str]:
    return {f.code for b in batches for f in b.faults}


def _times(batches: list[SampleBatch]) -> np.ndarray:
    return np.concatenate([b.t for b in batches]) if batches else np.zeros(0)


def test_spec_samples_and_setpoints_flow(real_target: VirtualTarget) -> None:
    """On the real clock: the target serving from its thread, the station's re-sender in
    a thread of its own."""
    target = real_target
    bp = connect(target.address)
    try:
        assert isinstance(bp, Plant)
        assert bp.spec.name == "bridge:kinematic"
        assert bp.spec.tick == 0.001 and not bp.spec.lookahead and bp.simulated
        batches = _until(bp, _at(0.01), z=0.01)  # the platform follows the setpoint
        batches += _pump(bp, 0.1, z=0.01)
        t = _times(batches)
        assert len(t) > 50
        assert np.all(np.diff(t) > 0)  # time order across reads
        s = bp.stats()
        assert s.samples_in >= len(t) and s.garbage == s.foreign == 0
        assert "ENABLED" in s.target_state and "TRACKING" in s.target_state
        assert s.latency is not None and s.latency > 0
        assert s.response_count > 0
        assert not bp.drop_ball(0.5)  # no ball on this target: the operator's job
    finally:
        bp.close()
    _wait(lambda: not target.stats().status & pr.Status.ENABLED)  # close() disabled it
    assert target.stats().setpoints_applied > 0


def test_watchdog_after_20_ms_without_samples(world: Lockstep, target: VirtualTarget) -> None:
    bp = connect(target.address, clock=world)
    try:
        _until(bp, lambda bs: sum(len(b) for b in bs) > 20)
        target.stop()
        age = bp.stats().last_sample_age
        assert age is not None
        t_last = world.now() - age  # the last sample's arrival
        reads = []
        while world.now() < t_last + 0.08:
            b = bp.read()
            reads.append((world.now(), b))
        assert all(len(b) == 0 for _, b in reads), "reads return (empty) without the target"
        up = [t for t, b in reads if "bridge.watchdog" in _codes([b])]
        # up with the first read more than 20 ms after the last sample, and it stays up
        assert t_last + 0.02 < up[0] <= t_last + 0.02 + bp.config.read_timeout + 1e-9
        assert up == [t for t, _ in reads if t >= up[0]]
        s = bp.stats()
        assert s.watchdog_active and s.watchdog_trips == 1 and not s.connected
        assert s.last_sample_age == pytest.approx(world.now() - t_last, abs=1e-9)
    finally:
        bp.close()


def test_foreign_datagrams_are_ignored_and_counted(world: Lockstep, target: VirtualTarget) -> None:
    """Datagrams from another address are dropped before anything else, even one whose
    MAC checks out (someone with the key, or a recording, sent from elsewhere)."""
    bp = connect(target.address, clock=world)
    intruder = Raw(world)
    try:
        _pump(bp, 0.05)
        z = np.zeros((1, 6))
        fake = pr.SampleBatchMsg(
            0, 0, target.boot, 0, 0, 0, np.array([1e6]), z + 9, z, z, np.zeros(1, np.uint32)
        )
        keys = bp._link.session.keys
        assert keys is not None
        forged = pr.encode(fake, 10**6, keys.to_station, keys.session)  # a key holder's
        hb = pr.encode(pr.Heartbeat(0.0), 1, hello_keys(DEVELOPMENT_KEY)[1])
        for data in (forged, b"garbage", hb):
            intruder.send(data, bp.local_address)
        batches = _pump(bp, 0.1)
        s = bp.stats()
        assert s.foreign == 3
        assert s.garbage == s.unauthenticated == s.restarts == 0
        assert np.all(_times(batches) < 1e6)  # the forged sample never reached the loop
    finally:
        intruder.close()
        bp.close()


def test_relay_faults_are_survived_counted_and_ignored(
    world: Lockstep, target: VirtualTarget
) -> None:
    faults = LinkFaults(
        loss=0.1,
        delay=0.001,
        jitter=0.001,
        reorder=0.1,
        duplicate=0.1,
        garbage=0.1,
        corrupt=0.05,
    )
    cfg = RelayConfig(faults, faults, seed=7)
    with FaultRelay(target.address, config=cfg, clock=world) as relay:
        bp = connect(relay.address, clock=world)
        try:
            batches = _pump(bp, 1.0, z=0.02)
            t = _times(batches)
            assert _at(0.02)(batches)  # setpoints got through
            assert target.stats().timeouts == 0
        finally:
            bp.close()
        rs = relay.stats()
    s = bp.stats()
    assert np.all(np.diff(t) > 0)  # in order, no duplicate, whatever the link did
    assert s.batches_lost > 0 and 0.03 < s.loss < 0.3, s
    # each batch repeats the previous two batches' samples: lost batches cost fewer
    # samples (none at one sample a batch unless three in a row are lost)
    assert s.samples_missing < s.batches_lost, s
    assert s.stale_samples > 0
    assert s.duplicates > 0 and s.reordered > 0
    assert s.garbage > 0  # injected junk, counted ...
    assert s.unauthenticated > 0  # ... and corrupted datagrams, whose MAC fails ...
    assert s.foreign == 0  # ... and not mistaken for another sender
    assert rs.garbage > 0 and rs.corrupted > 0 and rs.dropped > 0
    ts = target.stats()
    assert ts.garbage > 0 and ts.unauthenticated > 0  # the target saw (and survived) both


def test_wrong_protocol_version_is_a_warning_and_ignored(
    world: Lockstep, target: VirtualTarget
) -> None:
    """Datagrams of another version cannot be authenticated: they change nothing (their
    samples never get in, so the watchdog trips of itself), and a run of them is a
    warning."""
    with FaultRelay(target.address, clock=world) as relay:
        bp = connect(relay.address, clock=world)
        try:
            _until(bp, _at(0.01), z=0.01)
            relay.set_faults(to_station=LinkFaults(wrong_version=1.0))
            bad = _until(
                bp,
                lambda bs: (
                    {"bridge.version", "bridge.watchdog"} <= _codes(bs)
                    and target.stats().timeouts == 1
                ),
                z=0.01,
            )
            first = next(i for i, b in enumerate(bad) if "bridge.version" in _codes([b]))
            assert all(len(b) == 0 for b in bad[first:])  # their samples never got in
            assert {f.severity for b in bad for f in b.faults if f.code == "bridge.version"} == {
                "warning"
            }
            s = bp.stats()
            assert s.wrong_version > 20 and s.garbage == s.unauthenticated == 0
            relay.set_faults(to_station=LinkFaults())
            good = _until(bp, lambda bs: _at(0.0)(bs) and "bridge.version" not in _codes(bs[-1:]))
            assert "bridge.watchdog" not in _codes(good[-1:])
            # blind, the station stopped steering: the target timed out and went to neutral
            # (reported once it is seen again; which batch carries it is a matter of timing)
            assert "bridge.setpoint_timeout" in _codes(bad + good)
            assert target.stats().timeouts == 1
            bp.reset()
            _until(bp, _at(0.01), z=0.01)
        finally:
            bp.close()


@pytest.mark.parametrize("same_boot", [False, True], ids=["new-boot", "clock-restart"])
def test_target_restart_is_detected_and_the_link_resumes(
    world: Lockstep, target: VirtualTarget, same_boot: bool
) -> None:
    """A restarted target: a new boot id, or (a target that keeps its boot id) only its
    clock starting again, seen in the new session's SPEC."""
    host, port = target.address
    bp = connect((host, port), clock=world)
    try:
        _until(bp, _at(0.01), z=0.01)
        _until(bp, lambda bs: sum(len(b) for b in bs) > 100)  # sequence well past 64
        boot = bp.stats().boot
        target.stop()
        world.advance(0.03)
        again = VirtualTarget(
            KinematicPlant(), host, port, boot=boot if same_boot else None, clock=world
        )
        with again as t2:
            batches = _until(
                bp,
                lambda bs: (
                    "bridge.restart" in _codes(bs)
                    and "ENABLED" in bp.stats().target_state
                    and sum(len(b) for b in bs) > 20
                ),
            )
            s = bp.stats()
            assert s.restarts == 1 and s.boot == t2.boot
            assert (t2.boot == boot) is same_boot
            # the new target's clock restarted: the samples after the restart are kept
            assert _times(batches)[-1] < 2.0
    finally:
        bp.close()


def test_target_ramps_to_neutral_when_setpoints_stop(world: Lockstep) -> None:
    cfg = TargetConfig(ramp_min_time=0.2)
    with VirtualTarget(KinematicPlant(), port=0, config=cfg, clock=world) as target:
        bp = connect(target.address, config=BridgeConfig(loop_stall=0.05), clock=world)
        try:
            _until(bp, _at(0.03), z=0.03)
            world.advance(0.2)  # the loop stalls: keepalive stops after 50 ms, then silence
            batches = _until(  # setpoints again: ignored while latched
                bp, lambda bs: _at(0.0)(bs) and "AT_NEUTRAL" in bp.stats().target_state, z=0.03
            )
            z = np.concatenate([b.q[:, 2] for b in batches if len(b)])
            assert "bridge.setpoint_timeout" in _codes(batches)
            assert z[0] == pytest.approx(0.03, abs=1e-3)  # the ramp starts where it was
            assert np.all(np.diff(z) <= 1e-12)  # ... goes down monotonically, smoothly
            assert np.max(np.abs(np.diff(z))) < 0.03 * 0.01
            s = bp.stats()
            assert "SETPOINT_TIMEOUT" in s.target_state
            assert target.stats().timeouts == 1 and target.stats().setpoints_ignored > 0
            bp.reset()  # the operator resets: the target follows again
            after = _until(bp, _at(0.01), z=0.01)
            assert "bridge.setpoint_timeout" not in _codes(after[-1:])
        finally:
            bp.close()


def test_estop_latches_until_reset(world: Lockstep, target: VirtualTarget) -> None:
    bp = connect(target.address, clock=world)
    try:
        _until(bp, _at(0.01), z=0.01)
        bp.estop()
        batches = _until(bp, _at(0.0), z=0.01)  # ramped to neutral, setpoints ignored
        est = [f for b in batches for f in b.faults if f.code == "bridge.estop"]
        assert est and all(f.severity == "estop" for f in est)
        assert "bridge.estop" in _codes(batches[-1:])  # latched
        bp.reset()
        after = _until(bp, _at(0.01), z=0.01)
        assert "bridge.estop" not in _codes(after[-1:])
    finally:
        bp.close()


def test_setpoints_outside_the_workspace_are_refused_by_the_target(
    world: Lockstep, target: VirtualTarget
) -> None:
    bp = connect(target.address, clock=world)
    try:
        _until(bp, _at(0.01), z=0.01)
        # far beyond any stroke, as if the station's guard had failed
        batches = _until(bp, lambda bs: "limit.target" in _codes(bs), z=0.5)
        assert all(np.all(b.q[:, 2] <= 0.01 + 1e-9) for b in batches)
    finally:
        bp.close()


def test_partial_and_stale_horizons_are_not_applied(world: Lockstep, target: VirtualTarget) -> None:
    """A raw station: part 1 without part 0, and an older horizon after a newer one."""
    s = RawStation(world)
    try:
        s.connect(target.address)
        s.send_msg(pr.Command(pr.MsgType.ENABLE, 1, 0.0), target.address)
        world.advance(0.02)
        one = np.ones((1, 6)) * 0.001

        def sp(hid: int, part: int, parts: int) -> None:
            msg = pr.SetpointHorizonMsg(0.0, hid, part, parts, np.array([100.0]), one)
            s.send_msg(msg, target.address)

        sp(10, 0, 1)
        sp(12, 1, 2)  # part 0 of horizon 12 never came
        sp(9, 0, 1)  # older than 10
        sp(10, 0, 1)  # a duplicate of the applied one
        world.advance(0.002)
        st = target.stats()
        assert st.setpoints_applied == 1 and st.setpoints_ignored == 3
    finally:
        s.close()


def test_target_survives_garbage_and_answers_hello(world: Lockstep, target: VirtualTarget) -> None:
    """Junk, another version and a HELLO under another key: counted, never answered;
    a HELLO with the key: a SPEC."""
    s = RawStation(world)
    other = StationSession(BridgeKey(b"another booth's key!", "test"))
    try:
        hello = s.session.hello(0.0)
        for junk in (b"", b"TFLX", b"\xff" * 100, hello[:-1]):
            s.send(junk, target.address)
        s.send(hello[:4] + b"\x07\x00" + hello[6:], target.address)
        s.send(other.hello(0.0), target.address)
        world.advance(0.002)
        assert s.recv_all() == []  # none of them answered
        spec = s.connect(target.address)
        assert spec.boot == target.boot and spec.spec.name == "kinematic"
        world.advance(0.002)
        assert {type(m) for m in s.messages()} == {pr.SampleBatchMsg}
        st = target.stats()
        assert (st.garbage, st.wrong_version, st.unauthenticated) == (4, 1, 1)
        assert st.handler_errors == 0 and st.peer == s.address
    finally:
        s.close()


@pytest.mark.parametrize("stall", [0.1, 0.2])
def test_a_loop_that_plans_for_100_ms_does_not_trip_the_target(
    world: Lockstep, target: VirtualTarget, stall: float
) -> None:
    """The re-sender keeps the target fed through a long loop iteration (up to
    ``loop_stall``, 0.15 s); a loop stalled for longer lets the target time out."""
    bp = connect(target.address, clock=world)  # keepalive on, loop_stall 0.15 s
    try:
        _until(bp, _at(0.02), z=0.02)
        sent = bp.stats().setpoint_datagrams
        world.advance(stall)  # one long iteration (a plan computed on a loaded machine)
        resent = bp.stats().setpoint_datagrams - sent
        batches = _pump(bp, 0.1, z=0.02)
        if stall < bp.config.loop_stall:
            # checked every 5 ms, sent when the last went 10 ms ago or more: every 10-15 ms
            assert resent >= stall / (1.5 * bp.config.resend_interval) - 1
            assert "bridge.setpoint_timeout" not in _codes(batches)
            assert target.stats().timeouts == 0
            assert _at(0.02)(batches)
        else:  # re-sent for loop_stall, then silence: the target's 50 ms timeout acts
            assert 0 < resent <= bp.config.loop_stall / bp.config.resend_interval + 1
            assert "bridge.setpoint_timeout" in _codes(batches)
            assert target.stats().timeouts == 1
    finally:
        bp.close()


def test_each_batch_repeats_the_previous_two_batches(
    world: Lockstep, target: VirtualTarget
) -> None:
    s = RawStation(world)
    try:
        s.connect(target.address)
        world.advance(0.06)
        batches = [m.t for m in s.messages() if isinstance(m, pr.SampleBatchMsg)]
        assert len(batches) == 60
        new = [batches[0]]  # the samples each batch adds
        for prev, b in itertools.pairwise(batches):
            new.append(b[b > prev[-1]])
        for k in range(3, len(batches)):
            want = np.concatenate([new[k - 2], new[k - 1], new[k]])[-pr.MAX_SAMPLES :]
            assert np.array_equal(batches[k], want)
    finally:
        s.close()


def test_drop_ball_over_the_protocol_on_a_simulation_target(world: Lockstep) -> None:
    """DROP_BALL (simulation targets only): the lumped plant's ball falls and hits the
    plate; the contact force comes back through the bridge in tau_z = -F_c."""
    from sim.lumped import LumpedParams, LumpedPlant1D

    with VirtualTarget(LumpedPlant1D(LumpedParams()), port=0, clock=world) as target:
        bp = connect(target.address, clock=world)
        try:
            assert bp.spec.can_drop_ball and bp.simulated
            _until(bp, lambda bs: sum(len(b) for b in bs) > 10)
            assert bp.drop_ball(0.2)
            # free fall from 0.2 m: about 0.2 s to the plate, then a contact spike
            batches = _until(bp, lambda bs: any(np.any(b.tau[:, 2] < -5.0) for b in bs))
            t = _times(batches)
            f = -np.concatenate([b.tau[:, 2] for b in batches])
            t_hit = t[np.argmax(f > 1.0)]
            assert 0.1 < t_hit - t[0] < 0.5
            assert target.stats().commands_applied == 2  # ENABLE, DROP_BALL (once)
        finally:
            bp.close()


def test_late_setpoints_are_applied_from_the_next_tick(
    world: Lockstep, target: VirtualTarget
) -> None:
    """A horizon whose start already passed at the target (link latency): the target
    applies the rest from its next tick on, the pose there interpolated."""
    # every datagram to the target 3 ms late: the horizon's first 3 ms are past on arrival
    late = RelayConfig(to_target=LinkFaults(delay=0.003))
    relay = FaultRelay(target.address, config=late, clock=world).start()
    bp = connect(relay.address, clock=world)
    try:
        batches = _until(bp, lambda bs: sum(len(b) for b in bs) > 10)
        t_now = _times(batches)[-1]
        pose = np.zeros((2, 6))
        pose[:, 2] = [0.0, 0.02]  # a ramp that began 50 ms ago and ends in 50 ms
        bp.command(SetpointHorizon(np.array([t_now - 0.05, t_now + 0.05]), pose))
        applied = target.stats().setpoints_applied
        after = _until(bp, _at(0.02))
        st = target.stats()
        assert st.setpoints_late == st.setpoints_applied > applied
        z = np.concatenate([b.q[:, 2] for b in after if len(b)])
        tz = _times([b for b in after if len(b)])
        mid = (tz > t_now + 0.01) & (tz < t_now + 0.04)
        expected = 0.02 * (tz[mid] - (t_now - 0.05)) / 0.1
        assert np.allclose(z[mid], expected, atol=1e-9)  # on the original line
    finally:
        bp.close()
        relay.stop()


def test_a_target_that_stops_on_its_own_is_an_error_with_the_batch_that_shows_it(
    world: Lockstep, target: VirtualTarget
) -> None:
    """The target's own stop (its panel, a drive): the station reads the status bits of
    every batch and reports ``bridge.disabled`` (an error: the station goes to fault) in
    the very read whose batch first shows the target disabled; never before it was
    enabled, nor after the station's own reset."""
    bp = connect(target.address, clock=world)
    try:
        start = _until(bp, _at(0.01), z=0.01)  # enabled, tracking
        assert not {"bridge.disabled", "bridge.not_tracking"} & _codes(start)
        target.local_stop()
        t_stop = world.now()
        while True:
            assert world.now() < t_stop + 0.01, bp.stats()
            b = bp.read()
            if len(b):
                _hold(bp, 0.01)
            if not bp.stats().target_status & pr.Status.ENABLED:
                break
            assert "bridge.disabled" not in _codes([b])
        faults = [f for f in b.faults if f.code == "bridge.disabled"]
        assert len(faults) == 1 and faults[0].severity == "error"
        assert world.now() == pytest.approx(t_stop + 0.001)  # the target's next tick
        assert "bridge.disabled" in _codes(_pump(bp, 0.02, z=0.01))  # while it lasts
        bp.reset()  # the operator resets: enabled again, no fault
        after = _until(bp, _at(0.01), z=0.01)
        assert not {"bridge.disabled", "bridge.not_tracking"} & _codes(after[-1:])
    finally:
        bp.close()
