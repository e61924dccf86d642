"""The robot link's authentication: keys, MAC, replay window, handshake (no sockets)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from app.bridge import protocol as pr
from app.bridge.auth import (
    DEVELOPMENT_KEY,
    KEY_ENV,
    WINDOW,
    BridgeKey,
    BridgeKeyError,
    DropRun,
    ReplayWindow,
    hello_keys,
    load_key,
    read_key_file,
    session_keys,
)
from app.bridge.kinematic import KinematicPlant
from app.bridge.session import Dropped, Opened, StationSession, TargetSessions

KEY = BridgeKey(bytes(range(32)), "test vector")
SPEC = KinematicPlant().spec
STATION: tuple[str, int] = ("10.0.0.2", 50000)
OTHER: tuple[str, int] = ("10.0.0.9", 50001)


# ------------------------------------------------------------------------- the key


def _key_file(tmp_path: Path, text: str, mode: int = 0o600) -> Path:
    p = tmp_path / "bridge.key"
    p.write_text(text)
    os.chmod(p, mode)
    return p


def test_a_key_file_is_read_and_the_key_never_shown(tmp_path: Path) -> None:
    secret = "00112233445566778899aabbccddeeff" * 2
    key = read_key_file(_key_file(tmp_path, f"  {secret[:40]}\n{secret[40:]}\n"))
    assert key.secret == bytes.fromhex(secret) and not key.dev
    for shown in (repr(key), str(key), f"{key}", repr([key])):
        assert secret not in shown and secret[:8] not in shown and "bridge.key" in shown
    assert key.key_id in repr(key) and len(key.key_id) == 8


@pytest.mark.parametrize(
    ("text", "mode", "why"),
    [
        ("00" * 15, 0o600, "at least 16"),
        ("not hex at all, not at all", 0o600, "not hex"),
        ("00" * 32, 0o644, "readable by others"),
        ("\xe9" * 32, 0o600, "cannot read"),
    ],
)
def test_bad_key_files_are_refused_without_showing_them(
    tmp_path: Path, text: str, mode: int, why: str
) -> None:
    p = _key_file(tmp_path, text, mode)
    with pytest.raises(BridgeKeyError, match=why) as e:
        read_key_file(p)
    assert text not in str(e.value)
    with pytest.raises(BridgeKeyError, match="cannot read"):
        read_key_file(tmp_path / "missing.key")


def test_the_key_comes_from_the_setting_else_the_development_key(tmp_path: Path) -> None:
    p = _key_file(tmp_path, "ab" * 32)
    assert load_key(p).secret == bytes.fromhex("ab" * 32)
    assert load_key(env={KEY_ENV: str(p)}).secret == bytes.fromhex("ab" * 32)
    assert load_key(env={}) is DEVELOPMENT_KEY and DEVELOPMENT_KEY.dev
    assert load_key(env={KEY_ENV: ""}) is DEVELOPMENT_KEY


def test_the_key_schedule_matches_the_vector_in_protocol_md() -> None:
    """PROTOCOL.md, section 2: PSK 00 01 .. 1f, N_s = 16 x 11, N_t = 16 x 22, session
    0x01020304, and a HEARTBEAT(1.5, 1) with sequence number 1 in it."""
    hs, ht = hello_keys(KEY)
    assert hs.hex() == "2e11f58ade756f0242b49fc1b02471f9ec981d7ef46d7764a2b4d7948a3911a5"
    assert ht.hex() == "c3a3fe00a90ccc40bff05ddfeb777c9a011aae70cafd429dcff6fbfae059aabf"
    sk = session_keys(KEY, b"\x11" * 16, b"\x22" * 16, 0x01020304)
    assert sk.to_target.hex() == (
        "468f381c418173975ea0bcf964144dd2da79d1988c5275889f131814a788a2fa"
    )
    assert sk.to_station.hex() == (
        "6f2261ebd5d4d414dc81744ad6a66af835cacee7f7c08c7ce7cf2a3b27e8c767"
    )
    data = pr.encode(pr.Heartbeat(1.5, 1), 1, sk.to_target, 0x01020304)
    assert data.hex() == (
        "54464c58020005001000000004030201010000000000000000000000"
        "0000f83f0100000000000000a6f590cf369055c037404f20387962b0"
    )


# ------------------------------------------------------------------ replay window


@settings(max_examples=200, deadline=None)
@given(seqs=st.lists(st.integers(0, 300), max_size=200))
def test_the_replay_window_takes_each_number_once_and_none_too_old(seqs: list[int]) -> None:
    """Against a plain model: the set of numbers taken and the newest."""
    w = ReplayWindow()
    taken: set[int] = set()
    hi = 0
    for s in seqs:
        d = w.check(s)
        if s <= 0 or s <= hi - WINDOW:
            assert d == -2
        elif s in taken:
            assert d == -1
        elif s > hi:
            assert d == s - hi
        else:
            assert d == 0
        if d >= 0:
            w.accept(s)
            taken.add(s)
            hi = max(hi, s)


def test_a_run_of_drops_is_a_run_only_while_it_lasts() -> None:
    run = DropRun(count=5, window=1.0)
    for k in range(4):
        run.note(0.1 * k)
    assert not run.active(0.4)
    run.note(0.5)
    assert run.active(0.5) and run.in_window(0.5) == 5
    assert not run.active(1.2)  # the oldest of the five is more than 1 s old


# ---------------------------------------------------------------------- handshake


def _spec(target: TargetSessions, hello: bytes, addr: tuple[str, int], now: float) -> bytes:
    got = target.open(hello, addr, now)
    assert isinstance(got, Opened) and isinstance(got.message, pr.Hello)
    peer, n_t = target.offer(got.message, addr, now)
    data = target.seal(pr.Spec(SPEC, 7, now, True, got.message.nonce, n_t), peer)
    assert data is not None
    return data


def _handshake(
    station: StationSession, target: TargetSessions, addr: tuple[str, int] = STATION
) -> Opened | Dropped:
    spec = _spec(target, station.hello(0.0), addr, 0.0)
    got = station.open(spec)
    assert isinstance(got, Opened) and got.new_session
    sealed = station.seal(pr.Heartbeat(0.0))
    assert sealed is not None
    return target.open(sealed[1], addr, 0.01)


def test_a_handshake_binds_a_session_both_ways() -> None:
    station, target = StationSession(KEY), TargetSessions(KEY)
    assert station.seal(pr.Heartbeat(0.0)) is None  # nothing before the SPEC
    got = _handshake(station, target)
    assert isinstance(got, Opened) and got.new_session
    assert target.current is not None and target.current.address == STATION
    assert target.current.keys == station.keys
    data = target.seal(pr.Heartbeat(1.0, 0))
    assert data is not None
    back = station.open(data)
    assert isinstance(back, Opened) and back.advance == 1
    # a datagram back to its sender (reflected) does not check out: keys per direction
    assert station.open(station.seal(pr.Heartbeat(0.0))[1]) == Dropped("unauthenticated")  # type: ignore[index]


def test_recordings_of_the_handshake_change_nothing() -> None:
    station, target = StationSession(KEY), TargetSessions(KEY)
    hello = station.hello(0.0)
    spec = _spec(target, hello, STATION, 0.0)
    assert isinstance(station.open(spec), Opened)
    sealed = station.seal(pr.Heartbeat(0.0))
    assert sealed is not None
    assert isinstance(target.open(sealed[1], STATION, 0.0), Opened)
    session = target.current
    # the HELLO again: a new session offered, the current one untouched
    got = target.open(hello, STATION, 0.5)
    assert isinstance(got, Opened) and isinstance(got.message, pr.Hello)
    target.offer(got.message, STATION, 0.5)
    assert target.current is session
    # the SPEC again: answers no HELLO of ours any more
    assert station.open(spec) == Dropped("duplicates")  # same session, same number
    other = StationSession(KEY)
    assert other.open(spec) == Dropped("unauthenticated")  # another station's nonce
    # the confirmation again: seen
    assert target.open(sealed[1], STATION, 0.6) == Dropped("duplicates")
    assert target.current is session


def test_another_key_gets_nowhere() -> None:
    wrong = BridgeKey(b"\x01" * 32, "the wrong key")
    station, target = StationSession(wrong), TargetSessions(KEY)
    assert target.open(station.hello(0.0), STATION, 0.0) == Dropped("unauthenticated")
    # a SPEC that answers the station's HELLO (its nonce travels in clear), under keys
    # made from another key
    station = StationSession(KEY)
    hello = pr.decode(station.hello(0.0), hello_keys(KEY)[0]).message
    assert isinstance(hello, pr.Hello)
    n_t = b"\x33" * 16
    sk = session_keys(wrong, hello.nonce, n_t, 5)
    spec = pr.encode(pr.Spec(SPEC, 7, 0.0, True, hello.nonce, n_t), 1, sk.to_station, 5)
    assert station.open(spec) == Dropped("unauthenticated")
    assert station.keys is None


def test_a_second_station_waits_until_the_first_disabled_it_or_fell_silent() -> None:
    target = TargetSessions(KEY, peer_silence=1.0)
    assert isinstance(_handshake(StationSession(KEY), target), Opened)
    first = target.current
    assert first is not None
    assert not target.may_serve(OTHER, 0.5)
    # offered while the first was silent, confirmed once it is back: refused
    assert target.may_serve(OTHER, 1.2)
    late = StationSession(KEY)
    spec = _spec(target, late.hello(1.2), OTHER, 1.2)
    assert isinstance(late.open(spec), Opened)
    first.last_rx = 1.25
    sealed = late.seal(pr.Heartbeat(0.0))
    assert sealed is not None
    assert target.open(sealed[1], OTHER, 1.3) == Dropped("foreign")
    assert target.current is first
    # released by an authenticated DISABLE (the target sets it): served at once
    first.released = True
    assert target.may_serve(OTHER, 1.31)
    assert isinstance(_handshake(StationSession(KEY), target, OTHER), Opened)
    assert target.current is not None and target.current.address == OTHER
