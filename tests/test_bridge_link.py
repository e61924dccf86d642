"""The bridge over loopback UDP: client, virtual target and fault relay, for real.

The target serves the ideal kinematic platform (app.bridge.kinematic): what the client
reads is exactly what it commanded, so every fault shows up as a clean difference.
"""

from __future__ import annotations

import itertools
import socket
import time
from collections.abc import Callable, Iterator

import numpy as np
import pytest

from app.bridge import protocol as pr
from app.bridge.client import BridgeConfig, BridgeError, BridgePlant
from app.bridge.kinematic import KinematicPlant
from app.bridge.relay import FaultRelay, LinkFaults, RelayConfig
from app.bridge.target import TargetConfig, VirtualTarget
from app.plant import Plant, SampleBatch, SetpointHorizon


@pytest.fixture
def target() -> Iterator[VirtualTarget]:
    t = VirtualTarget(KinematicPlant(), port=0).start()
    yield t
    t.stop()


def _hold(bp: BridgePlant, z: float) -> None:
    """Command a constant height from the next tick on."""
    t0 = max(bp._last_t, 0.0) + bp.spec.tick
    pose = np.zeros((2, 6))
    pose[:, 2] = z
    bp.command(SetpointHorizon(np.array([t0, t0 + 0.01]), pose))


def _pump(bp: BridgePlant, seconds: float, z: float | None = None) -> list[SampleBatch]:
    """Read for ``seconds`` (wall clock), commanding height ``z`` after each batch."""
    out = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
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
    """Read (commanding ``z``) until ``done(batches)``; a generous deadline, so that a
    loaded machine makes the test slower, not wrong."""
    out: list[SampleBatch] = []
    end = time.monotonic() + timeout
    while time.monotonic() < end:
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
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"condition not met within {timeout} s")
        time.sleep(0.005)


def _codes(batches: list[SampleBatch]) -> set[str]:
    return {f.code for b in batches for f in b.faults}


def _times(batches: list[SampleBatch]) -> np.ndarray:
    return np.concatenate([b.t for b in batches]) if batches else np.zeros(0)


def test_spec_samples_and_setpoints_flow(target: VirtualTarget) -> None:
    bp = BridgePlant(target.address)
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


def test_watchdog_after_20_ms_without_samples(target: VirtualTarget) -> None:
    bp = BridgePlant(target.address)
    try:
        _until(bp, lambda bs: sum(len(b) for b in bs) > 20)
        target.stop()
        t_stop = time.monotonic()
        batches = _pump(bp, 0.08)
        empty = [b for b in batches if len(b) == 0]
        assert empty, "reads must return (empty) without the target"
        wd = [b for b in batches if any(f.code == "bridge.watchdog" for f in b.faults)]
        assert wd and all(len(b) == 0 for b in wd)
        t_stats = time.monotonic()
        s = bp.stats()
        assert s.watchdog_active and s.watchdog_trips >= 1 and not s.connected
        # a datagram already in flight when the target stopped may land just after
        assert s.last_sample_age is not None and s.last_sample_age >= t_stats - t_stop - 0.005
    finally:
        bp.close()


def test_foreign_datagrams_are_ignored_and_counted(target: VirtualTarget) -> None:
    bp = BridgePlant(target.address)
    intruder = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        _pump(bp, 0.05)
        z = np.zeros((1, 6))
        fake = pr.SampleBatchMsg(
            0, 0, target.boot, 0, 0, 0, np.array([1e6]), z + 9, z, z, np.zeros(1, np.uint32)
        )
        for data in (pr.encode(fake, 123456), b"garbage", pr.encode(pr.Heartbeat(0.0), 1)):
            intruder.sendto(data, bp.local_address)
        batches = _pump(bp, 0.1)
        s = bp.stats()
        assert s.foreign == 3
        assert s.garbage == 0 and s.restarts == 0
        assert np.all(_times(batches) < 1e6)  # the forged sample never reached the loop
    finally:
        intruder.close()
        bp.close()


def test_relay_faults_are_survived_counted_and_ignored(target: VirtualTarget) -> None:
    faults = LinkFaults(
        loss=0.1,
        delay=0.001,
        jitter=0.001,
        reorder=0.1,
        duplicate=0.1,
        garbage=0.1,
        corrupt=0.05,
    )
    with FaultRelay(target.address, config=RelayConfig(faults, faults, seed=7)) as relay:
        bp = BridgePlant(relay.address)
        try:
            batches = _pump(bp, 1.0, z=0.02)
            t = _times(batches)
            # setpoints get through (again, should a starved machine have let the target
            # time out: then after a reset)
            if target.stats().timeouts:
                bp.reset()
            _until(bp, _at(0.02), z=0.02)
        finally:
            bp.close()
        rs = relay.stats()
    s = bp.stats()
    assert np.all(np.diff(t) > 0)  # in order, no duplicate, whatever the link did
    assert s.batches_lost > 0 and 0.03 < s.loss < 0.3, s
    # each batch repeats the previous two batches' samples: lost batches cost fewer
    # samples (none at one sample a batch unless three in a row are lost; a loaded
    # machine's catch-up batches of several samples are repeated only partly)
    assert s.samples_missing < s.batches_lost, s
    assert s.stale_samples > 0
    assert s.duplicates > 0 and s.reordered > 0
    assert s.garbage > 0  # injected junk and corrupted datagrams, counted ...
    assert s.foreign == 0  # ... and not mistaken for another sender
    assert rs.garbage > 0 and rs.corrupted > 0 and rs.dropped > 0
    assert target.stats().garbage > 0  # the target saw (and survived) junk too


def test_wrong_protocol_version_is_a_fault_and_ignored(target: VirtualTarget) -> None:
    cfg = BridgeConfig(fault_hold=0.1)
    with FaultRelay(target.address) as relay:
        bp = BridgePlant(relay.address, config=cfg)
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
            s = bp.stats()
            assert s.wrong_version > 20 and s.garbage == 0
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


@pytest.mark.parametrize("same_boot", [False, True], ids=["new-boot", "sequence-reset"])
def test_target_restart_is_detected_and_the_link_resumes(
    target: VirtualTarget, same_boot: bool
) -> None:
    """A restarted target: a new boot id, or (a target without one) only its sequence
    numbers starting again."""
    host, port = target.address
    bp = BridgePlant((host, port))
    try:
        _until(bp, _at(0.01), z=0.01)
        _until(bp, lambda bs: sum(len(b) for b in bs) > 100)  # sequence well past 64
        boot = bp.stats().boot
        target.stop()
        time.sleep(0.03)
        with VirtualTarget(KinematicPlant(), host, port, boot=boot if same_boot else None) as t2:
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


def test_target_ramps_to_neutral_when_setpoints_stop() -> None:
    cfg = TargetConfig(ramp_min_time=0.2)
    with VirtualTarget(KinematicPlant(), port=0, config=cfg) as target:
        bp = BridgePlant(target.address, config=BridgeConfig(loop_stall=0.05))
        try:
            _until(bp, _at(0.03), z=0.03)
            time.sleep(0.2)  # the loop stalls: keepalive stops after 50 ms, then silence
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


def test_estop_latches_until_reset(target: VirtualTarget) -> None:
    bp = BridgePlant(target.address)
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
    target: VirtualTarget,
) -> None:
    bp = BridgePlant(target.address)
    try:
        _until(bp, _at(0.01), z=0.01)
        # far beyond any stroke, as if the station's guard had failed
        batches = _until(bp, lambda bs: "limit.target" in _codes(bs), z=0.5)
        assert all(np.all(b.q[:, 2] <= 0.01 + 1e-9) for b in batches)
    finally:
        bp.close()


def test_partial_and_stale_horizons_are_not_applied(target: VirtualTarget) -> None:
    """A raw station: part 1 without part 0, and an older horizon after a newer one."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(1.0)
    try:
        s.sendto(pr.encode(pr.Hello(0.0), 1), target.address)
        s.sendto(pr.encode(pr.Command(pr.MsgType.ENABLE, 1, 0.0), 2), target.address)
        time.sleep(0.02)
        one = np.ones((1, 6)) * 0.001

        def sp(seq: int, hid: int, part: int, parts: int) -> None:
            msg = pr.SetpointHorizonMsg(0.0, hid, part, parts, np.array([100.0]), one)
            s.sendto(pr.encode(msg, seq), target.address)

        sp(3, 10, 0, 1)
        sp(4, 12, 1, 2)  # part 0 of horizon 12 never came
        sp(5, 9, 0, 1)  # older than 10
        sp(6, 10, 0, 1)  # a duplicate of the applied one
        time.sleep(0.05)
        st = target.stats()
        assert st.setpoints_applied == 1 and st.setpoints_ignored == 3
    finally:
        s.close()


def test_target_survives_garbage_and_answers_hello(target: VirtualTarget) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(1.0)
    try:
        s.sendto(pr.encode(pr.Hello(0.0), 1), target.address)
        for junk in (b"", b"TFLX", b"\xff" * 100, pr.encode(pr.Hello(0.0), 2)[:-1]):
            s.sendto(junk, target.address)
        s.sendto(pr.encode(pr.Hello(0.0), 3, version=7), target.address)
        s.sendto(pr.encode(pr.Hello(0.0), 4), target.address)
        kinds = set()
        for _ in range(50):
            dg = pr.decode(s.recv(2048))
            kinds.add(type(dg.message).__name__)
            if isinstance(dg.message, pr.ErrorReport):
                kinds.add(dg.message.fault_code)
            if {"Spec", "bridge.version"} <= kinds:
                break
        assert {"Spec", "bridge.version"} <= kinds
        st = target.stats()
        assert st.garbage == 4 and st.wrong_version == 1 and st.handler_errors == 0
    finally:
        s.close()


def test_bad_target_addresses_are_clear_errors() -> None:
    quiet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    quiet.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(BridgeError, match=r"no SPEC from the target .* within 0.2 s"):
            BridgePlant(quiet.getsockname(), config=BridgeConfig(hello_timeout=0.2))
    finally:
        quiet.close()
    with pytest.raises(BridgeError, match="port 0"):
        BridgePlant(("127.0.0.1", 0))
    with pytest.raises(BridgeError, match="host"):
        BridgePlant(("no-such-host.invalid", 4000))
    bp = BridgePlant(
        ("127.0.0.1", 9), spec=KinematicPlant().spec, config=BridgeConfig(enable=False)
    )
    try:
        with pytest.raises(ValueError, match="drop height"):
            bp.drop_ball(-1.0)
    finally:
        bp.close()


def test_a_loop_that_plans_for_100_ms_does_not_trip_the_target(target: VirtualTarget) -> None:
    bp = BridgePlant(target.address)  # keepalive on, loop_stall 0.15 s
    try:
        _until(bp, _at(0.02), z=0.02)
        bp.clear_response_times()
        time.sleep(0.1)  # one long iteration (a plan computed on a loaded machine)
        batches = _pump(bp, 0.1, z=0.02)
        if bp.stats().stall_max > 0.04:
            pytest.skip(f"the process was not scheduled for {bp.stats().stall_max:.3f} s")
        assert "bridge.setpoint_timeout" not in _codes(batches)
        assert target.stats().timeouts == 0
        assert _at(0.02)(batches)
    finally:
        bp.close()


def test_bridge_params_build_the_plant_and_name_bad_addresses(target: VirtualTarget) -> None:
    from pydantic import ValidationError

    from app.bridge.client import BridgeParams, make_bridge, parse_hostport

    host, port = target.address
    bp = make_bridge({"target": f"{host}:{port}", "local": "127.0.0.1:0"})
    try:
        assert bp.spec.name == "bridge:kinematic" and bp.paces_loop
    finally:
        bp.close()
    assert parse_hostport("robot.local:47600") == ("robot.local", 47600)
    for bad in ("47600", "robot:", "robot:http", "robot:70000"):
        with pytest.raises(ValueError, match="target"):
            parse_hostport(bad)
    with pytest.raises(ValidationError, match="HOST:PORT"):
        BridgeParams(target="nowhere")
    with pytest.raises(ValidationError, match="watchdog"):
        BridgeParams(target="a:1", watchdog=0.0)


def test_each_batch_repeats_the_previous_two_batches(target: VirtualTarget) -> None:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(1.0)
    try:
        s.sendto(pr.encode(pr.Hello(0.0), 1), target.address)
        batches: list[np.ndarray] = []
        while len(batches) < 60:
            m = pr.decode(s.recv(2048)).message
            if isinstance(m, pr.SampleBatchMsg):
                batches.append(m.t)
        new = [batches[0]]  # the samples each batch adds
        for prev, b in itertools.pairwise(batches):
            new.append(b[b > prev[-1]])
        for k in range(3, len(batches)):
            want = np.concatenate([new[k - 2], new[k - 1], new[k]])[-pr.MAX_SAMPLES :]
            assert np.array_equal(batches[k], want)
    finally:
        s.close()


def test_drop_ball_over_the_protocol_on_a_simulation_target() -> None:
    """DROP_BALL (simulation targets only): the lumped plant's ball falls and hits the
    plate; the contact force comes back through the bridge in tau_z = -F_c."""
    from sim.lumped import LumpedParams, LumpedPlant1D

    with VirtualTarget(LumpedPlant1D(LumpedParams()), port=0) as target:
        bp = BridgePlant(target.address)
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
            assert target.stats().commands_applied >= 2  # ENABLE, DROP_BALL (once)
        finally:
            bp.close()


def test_late_setpoints_are_applied_from_the_next_tick(target: VirtualTarget) -> None:
    """A horizon whose start already passed at the target (link latency): the target
    applies the rest from its next tick on, the pose there interpolated."""
    bp = BridgePlant(target.address)
    try:
        batches = _until(bp, lambda bs: sum(len(b) for b in bs) > 10)
        t_now = _times(batches)[-1]
        pose = np.zeros((2, 6))
        pose[:, 2] = [0.0, 0.02]  # a ramp that began 50 ms ago and ends in 50 ms
        bp.command(SetpointHorizon(np.array([t_now - 0.05, t_now + 0.05]), pose))
        after = _until(bp, _at(0.02))
        # whether the target counts the horizon late depends on which datagram reaches it
        # first: command() sends it whole, while the client's re-sender sends only what
        # is still ahead; either way the pose must continue on the original line
        z = np.concatenate([b.q[:, 2] for b in after if len(b)])
        tz = _times([b for b in after if len(b)])
        mid = (tz > t_now + 0.01) & (tz < t_now + 0.04)
        expected = 0.02 * (tz[mid] - (t_now - 0.05)) / 0.1
        assert np.allclose(z[mid], expected, atol=1e-9)  # on the original line
    finally:
        bp.close()


def test_a_target_that_stops_on_its_own_is_an_error_with_the_batch_that_shows_it(
    target: VirtualTarget,
) -> None:
    """The target's own stop (its panel, a drive): the station reads the status bits of
    every batch and reports ``bridge.disabled`` (an error: the station goes to fault) in
    the very read whose batch first shows the target disabled; never before it was
    enabled, nor after the station's own reset."""
    bp = BridgePlant(target.address)
    try:
        start = _until(bp, _at(0.01), z=0.01)  # enabled, tracking
        assert not {"bridge.disabled", "bridge.not_tracking"} & _codes(start)
        target.local_stop()
        end = time.monotonic() + 5.0
        while True:
            assert time.monotonic() < end, bp.stats()
            b = bp.read()
            if len(b):
                _hold(bp, 0.01)
            if not bp.stats().target_status & pr.Status.ENABLED:
                break
            assert "bridge.disabled" not in _codes([b])
        faults = [f for f in b.faults if f.code == "bridge.disabled"]
        assert len(faults) == 1 and faults[0].severity == "error"
        assert "bridge.disabled" in _codes(_pump(bp, 0.02, z=0.01))  # while it lasts
        bp.reset()  # the operator resets: enabled again, no fault
        after = _until(bp, _at(0.01), z=0.01)
        assert not {"bridge.disabled", "bridge.not_tracking"} & _codes(after[-1:])
    finally:
        bp.close()
