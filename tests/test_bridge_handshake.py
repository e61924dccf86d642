"""The station's handshake (app.bridge.handshake, ``connect``): addresses, parameters
and keys that cannot work are clear errors; a target that answers is served, and what it
sends with its SPEC is the plant's first news."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import pytest

from app.bridge import protocol as pr
from app.bridge.auth import DEVELOPMENT_KEY
from app.bridge.client import BridgeConfig, BridgeError, connect
from app.bridge.kinematic import KinematicPlant
from app.bridge.lockstep import Lockstep
from app.bridge.session import Opened, TargetSessions
from app.bridge.target import VirtualTarget


@pytest.fixture
def world() -> Lockstep:
    return Lockstep()


@pytest.fixture
def real_target() -> Iterator[VirtualTarget]:
    t = VirtualTarget(KinematicPlant(), port=0).start()
    yield t
    t.stop()


def test_bad_target_addresses_are_clear_errors(world: Lockstep) -> None:
    quiet = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    quiet.bind(("127.0.0.1", 0))
    try:
        with pytest.raises(BridgeError, match=r"no SPEC from the target .* within 0.2 s"):
            connect(quiet.getsockname(), config=BridgeConfig(hello_timeout=0.2), clock=world)
        assert world.now() == pytest.approx(0.2)
    finally:
        quiet.close()
    with pytest.raises(BridgeError, match="port 0"):
        connect(("127.0.0.1", 0))
    with pytest.raises(BridgeError, match="host"):
        connect(("no-such-host.invalid", 4000))
    bp = connect(("127.0.0.1", 9), spec=KinematicPlant().spec, config=BridgeConfig(enable=False))
    try:
        with pytest.raises(ValueError, match="drop height"):
            bp.drop_ball(-1.0)
    finally:
        bp.close()


def test_bridge_params_build_the_plant_and_name_bad_addresses(
    real_target: VirtualTarget,
) -> None:
    from pydantic import ValidationError

    from app.bridge.client import BridgeParams, make_bridge, parse_hostport

    host, port = real_target.address
    bp = make_bridge({"target": f"{host}:{port}"})
    try:
        assert bp.spec.name == "bridge:kinematic" and bp.paces_loop
        assert bp.local_address[0] == "127.0.0.1"  # the interface that reaches the target
    finally:
        bp.close()
    with pytest.raises(ValidationError, match="not every one"):
        BridgeParams(target="a:1", local="0.0.0.0:0")
    assert parse_hostport("robot.local:47600") == ("robot.local", 47600)
    for bad in ("47600", "robot:", "robot:http", "robot:70000"):
        with pytest.raises(ValueError, match="target"):
            parse_hostport(bad)
    with pytest.raises(ValidationError, match="HOST:PORT"):
        BridgeParams(target="nowhere")
    with pytest.raises(ValidationError, match="watchdog"):
        BridgeParams(target="a:1", watchdog=0.0)


def test_the_link_key_comes_from_a_file_and_the_development_key_only_simulates(
    world: Lockstep, tmp_path: Path
) -> None:
    """Both ends with the key file: served. The station with another key (the
    development one): no answer at all. The development key and a target that is not a
    simulator: refused at both ends."""
    from app.bridge.auth import read_key_file
    from app.bridge.client import make_bridge

    path = tmp_path / "bridge.key"
    path.write_text("5a" * 32)
    path.chmod(0o600)
    key = read_key_file(path)
    with pytest.raises(ValueError, match="simulation targets only"):
        VirtualTarget(KinematicPlant(), port=0, simulated=False)  # the development key
    with VirtualTarget(KinematicPlant(), port=0, clock=world, key=key, simulated=False) as t:
        with pytest.raises(BridgeError, match="another key does not answer"):
            connect(t.address, clock=world, config=BridgeConfig(hello_timeout=0.2))
        assert t.stats().unauthenticated >= 2 and t.stats().peer is None
        bp = connect(t.address, clock=world, key=key)
        bp.close()
    with VirtualTarget(KinematicPlant(), port=0, key=key, simulated=False) as t:  # real clock
        host, port = t.address
        bp = make_bridge({"target": f"{host}:{port}", "key_file": str(path)})
        try:
            assert not bp.simulated and key.key_id in bp.stats().key
        finally:
            bp.close()
    target = VirtualTarget(KinematicPlant(), port=0, clock=world).start()
    try:
        target.simulated = False  # a real target someone gave the development key
        with pytest.raises(BridgeError, match="development key is for simulation"):
            connect(target.address, clock=world)
    finally:
        target.stop()


class _Talkative:
    """A bare target on the lockstep clock that answers a HELLO with its SPEC and, in
    the same breath, an ERROR in the new session; it reads and ignores the rest."""

    def __init__(self, world: Lockstep) -> None:
        self.world = world
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        h, p = self.sock.getsockname()[:2]
        self.address = (str(h), int(p))
        self.sessions = TargetSessions(DEVELOPMENT_KEY)
        world.attach(self.sock, self.drain)

    def drain(self) -> None:
        while True:
            try:
                data, addr = self.sock.recvfrom(2048)
            except BlockingIOError:
                return
            self.world.received(self.address)
            sender = (str(addr[0]), int(addr[1]))
            got = self.sessions.open(data, sender, self.world.now())
            if isinstance(got, Opened) and isinstance(got.message, pr.Hello):
                self._answer(got.message, sender)

    def _answer(self, hello: pr.Hello, to: tuple[str, int]) -> None:
        peer, n_t = self.sessions.offer(hello, to, 0.0)
        spec = pr.Spec(KinematicPlant().spec, 0x5EED, 0.0, True, hello.nonce, n_t)
        news = pr.ErrorReport(0.0, pr.ErrorCode.PLANT, "warning", "bridge.plant", "early news")
        for msg in (spec, news):
            data = self.sessions.seal(msg, peer)
            assert data is not None
            self.sock.sendto(data, to)
            self.world.sent(to)

    def close(self) -> None:
        self.world.detach(self.sock)
        self.sock.close()


def test_what_comes_with_the_spec_is_the_plants_first_news(world: Lockstep) -> None:
    """An ERROR right behind the SPEC, read in the handshake's last receive: the plant
    takes it as if it had read it itself (a fault in its first batch, counted)."""
    target = _Talkative(world)
    try:
        bp = connect(target.address, clock=world, config=BridgeConfig(keepalive=False))
        try:
            faults = bp.read().faults
            assert [(f.code, f.message, f.severity) for f in faults] == [
                ("bridge.plant", "target: early news", "warning")
            ]
            s = bp.stats()
            assert s.target_errors == 1 and s.boot == 0x5EED and bp.simulated
            assert s.last_error == "bridge.plant: early news"
        finally:
            bp.close()
    finally:
        target.close()
