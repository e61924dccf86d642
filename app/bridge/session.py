"""Sessions of the robot link: which datagram each end accepts (PROTOCOL.md, section 4).

Handshake, with fresh nonces from both sides:

1. station -> target: HELLO(N_s), session 0, under ``K_hello_st``;
2. target -> station: SPEC(N_s, N_t) in a new session S, under S's ``K_ts``;
3. station -> target: its first datagram in S (a HEARTBEAT at once), under ``K_st``:
   this confirms S, and only now does the target serve the station in S.

A HELLO may be a recording: it changes nothing at the target but a pending session
that only a holder of the key can confirm. A SPEC is bound to the station's nonce by
its keys, so only the answer to a HELLO just sent is taken. After that, every datagram
carries S and a MAC under the direction's key, and a sequence number that the replay
window takes once. Whatever fails any of this is dropped and counted, and changes
nothing: no state, no fault, no peer.

:class:`StationSession` is the station's end, :class:`TargetSessions` the target's
(with its rule for a second station: refused until the first has disabled the target or
been silent for ``peer_silence``). Both are pure bookkeeping: the caller owns the socket
and the clock.
"""

from __future__ import annotations

import math
import secrets
from collections import OrderedDict, deque
from dataclasses import dataclass, field
from typing import Literal, get_args

from app.bridge.auth import (
    NONCE_SIZE,
    BridgeKey,
    ReplayWindow,
    SessionKeys,
    hello_keys,
    session_keys,
    verify,
)
from app.bridge.protocol import (
    Busy,
    Frame,
    Hello,
    Message,
    MsgType,
    ProtocolError,
    WrongVersionError,
    decode_message,
    encode,
    parse_frame,
    spec_nonces,
)

Address = tuple[str, int]

PEER_SILENCE = 1.0
"""s a station must be silent (the target's peer watchdog) before another may take the
target over, unless it disabled the target first."""

DropReason = Literal[
    "garbage", "wrong_version", "unauthenticated", "duplicates", "replayed", "foreign"
]
DROPS: tuple[DropReason, ...] = get_args(DropReason)
"""Why a datagram is dropped, one counter each:

- ``garbage``: not a protocol-2 frame (length, magic), or authenticated but malformed;
- ``wrong_version``: another protocol version (it cannot be authenticated);
- ``unauthenticated``: the MAC does not check out under the key its session calls for,
  or an unknown session, or a SPEC that answers no HELLO of ours;
- ``duplicates``: authentic, its sequence number already seen within the window;
- ``replayed``: authentic, older than the window (a recording, or very late);
- ``foreign``: authentic but from another address than the session's peer, or a second
  station the target refuses.
"""


@dataclass(frozen=True, slots=True)
class Opened:
    """An accepted datagram."""

    seq: int
    message: Message
    advance: int
    """How far it moved the replay window's newest on (0: an older one, reordered)."""
    new_session: bool = False
    """The first datagram of a session: a SPEC at the station, the confirmation at the
    target."""


@dataclass(frozen=True, slots=True)
class Dropped:
    reason: DropReason
    version: int = 0


def _frame(data: bytes) -> Frame | Dropped:
    try:
        return parse_frame(data)
    except WrongVersionError as e:
        return Dropped("wrong_version", e.version)
    except ProtocolError:
        return Dropped("garbage")


def _windowed(rx: ReplayWindow, fr: Frame) -> int | Dropped:
    d = rx.check(fr.seq)
    if d == -1:
        return Dropped("duplicates")
    if d < 0:
        return Dropped("replayed")
    return d


def _message(fr: Frame) -> Message | Dropped:
    try:
        return decode_message(fr)
    except ProtocolError:
        return Dropped("garbage")  # authentic, malformed: the peer's fault, counted


class StationSession:
    """The station's end: its HELLO nonces, the current session, its sequence numbers."""

    def __init__(self, key: BridgeKey, nonces: int = 8) -> None:
        self.key = key
        self._hello_st, self._hello_ts = hello_keys(key)
        self._nonces: deque[bytes] = deque(maxlen=nonces)
        self.keys: SessionKeys | None = None
        self._tx = 0
        self._rx = ReplayWindow()

    @property
    def session(self) -> int | None:
        return None if self.keys is None else self.keys.session

    def hello(self, station_time: float) -> bytes:
        """A HELLO with a fresh nonce (kept: the SPEC must answer one of the last few)."""
        nonce = secrets.token_bytes(NONCE_SIZE)
        self._nonces.append(nonce)
        return encode(Hello(station_time, nonce), 0, self._hello_st)

    def seal(self, msg: Message) -> tuple[int, bytes] | None:
        """``msg`` in the current session: its sequence number and the datagram; None
        before the first SPEC."""
        if self.keys is None:
            return None
        self._tx += 1
        return self._tx, encode(msg, self._tx, self.keys.to_target, self.keys.session)

    def forget(self) -> None:
        """Leave the session (a target the station refuses)."""
        self.keys = None
        self._tx = 0
        self._rx = ReplayWindow()

    def open(self, data: bytes) -> Opened | Dropped:
        """Check a datagram from the target's address."""
        fr = _frame(data)
        if isinstance(fr, Dropped):
            return fr
        keys = self.keys
        if keys is not None and fr.session == keys.session:
            return self._in_session(keys, fr)
        if fr.kind == MsgType.SPEC:
            return self._spec(fr)
        if fr.kind == MsgType.BUSY and fr.session == 0:
            return self._busy(fr)
        return Dropped("unauthenticated")

    def _in_session(self, keys: SessionKeys, fr: Frame) -> Opened | Dropped:
        if not verify(keys.to_station, fr.body, fr.tag):
            return Dropped("unauthenticated")
        d = _windowed(self._rx, fr)
        if isinstance(d, Dropped):
            return d
        self._rx.accept(fr.seq)
        msg = _message(fr)
        return msg if isinstance(msg, Dropped) else Opened(fr.seq, msg, d)

    def _spec(self, fr: Frame) -> Opened | Dropped:
        nonces = spec_nonces(fr.payload)
        if nonces is None or nonces[0] not in self._nonces or fr.session == 0:
            return Dropped("unauthenticated")
        keys = session_keys(self.key, nonces[0], nonces[1], fr.session)
        if not verify(keys.to_station, fr.body, fr.tag) or fr.seq <= 0:
            return Dropped("unauthenticated")
        msg = _message(fr)
        if isinstance(msg, Dropped):
            return msg
        self._nonces.remove(nonces[0])  # one SPEC per HELLO
        self.keys, self._tx, self._rx = keys, 0, ReplayWindow()
        self._rx.accept(fr.seq)
        return Opened(fr.seq, msg, 1, new_session=True)

    def _busy(self, fr: Frame) -> Opened | Dropped:
        if not verify(self._hello_ts, fr.body, fr.tag):
            return Dropped("unauthenticated")
        msg = _message(fr)
        if isinstance(msg, Dropped):
            return msg
        if not isinstance(msg, Busy) or msg.station_nonce not in self._nonces:
            return Dropped("replayed")  # authentic, but no answer to a HELLO of ours
        self._nonces.remove(msg.station_nonce)
        return Opened(fr.seq, msg, 0)


@dataclass(eq=False)
class Peer:
    """A station's session at the target."""

    address: Address
    keys: SessionKeys
    created: float
    rx: ReplayWindow = field(default_factory=ReplayWindow)
    tx: int = 0
    last_rx: float = -math.inf
    released: bool = False
    """The station disabled the target (an authenticated DISABLE): another may come."""


class TargetSessions:
    """The target's end: its current peer, the sessions it offered and not yet
    confirmed (a few, for a short while), and its rule for a second station."""

    def __init__(
        self,
        key: BridgeKey,
        peer_silence: float = PEER_SILENCE,
        pending: int = 4,
        pending_ttl: float = 2.0,
    ) -> None:
        self.key = key
        self.peer_silence = peer_silence
        self._hello_st, self._hello_ts = hello_keys(key)
        self._pending: OrderedDict[Address, Peer] = OrderedDict()
        self._pending_max = pending
        self._pending_ttl = pending_ttl
        self.current: Peer | None = None

    def may_serve(self, addr: Address, now: float) -> bool:
        """Whether a station at ``addr`` may have a session now: there is none, or it is
        the current peer's address, or the current peer disabled the target or has been
        silent for longer than ``peer_silence``."""
        cur = self.current
        return (
            cur is None
            or cur.address == addr
            or cur.released
            or now - cur.last_rx > self.peer_silence
        )

    def offer(self, hello: Hello, addr: Address, now: float) -> tuple[Peer, bytes]:
        """A new session for the HELLO from ``addr``, pending until the station confirms
        it (one per address; a few in all, for ``pending_ttl``): the pending peer, to
        :meth:`seal` the SPEC to, and the target's nonce for that SPEC."""
        for a, p in list(self._pending.items()):
            if now - p.created > self._pending_ttl:
                del self._pending[a]
        taken = {p.keys.session for p in self._pending.values()}
        if self.current is not None:
            taken.add(self.current.keys.session)
        session = 0
        while session == 0 or session in taken:
            session = secrets.randbits(32)
        n_t = secrets.token_bytes(NONCE_SIZE)
        self._pending.pop(addr, None)
        peer = Peer(addr, session_keys(self.key, hello.nonce, n_t, session), now)
        self._pending[addr] = peer
        while len(self._pending) > self._pending_max:
            self._pending.popitem(last=False)
        return peer, n_t

    def pending(self, addr: Address) -> Peer | None:
        return self._pending.get(addr)

    def open(self, data: bytes, addr: Address, now: float) -> Opened | Dropped:
        """Check a datagram from ``addr``; a confirmed session becomes the current one."""
        fr = _frame(data)
        if isinstance(fr, Dropped):
            return fr
        cur = self.current
        if fr.session == 0:
            return self._hello(fr)
        if cur is not None and fr.session == cur.keys.session:
            return self._in_session(cur, fr, addr, now)
        p = self._pending.get(addr)
        if p is not None and fr.session == p.keys.session:
            return self._confirm(p, fr, addr, now)
        return Dropped("unauthenticated")

    def _hello(self, fr: Frame) -> Opened | Dropped:
        if fr.kind != MsgType.HELLO or not verify(self._hello_st, fr.body, fr.tag):
            return Dropped("unauthenticated")
        msg = _message(fr)
        return msg if isinstance(msg, Dropped) else Opened(fr.seq, msg, 0)

    def _in_session(self, peer: Peer, fr: Frame, addr: Address, now: float) -> Opened | Dropped:
        if not verify(peer.keys.to_target, fr.body, fr.tag):
            return Dropped("unauthenticated")
        if addr != peer.address:
            return Dropped("foreign")
        d = _windowed(peer.rx, fr)
        if isinstance(d, Dropped):
            return d
        peer.rx.accept(fr.seq)
        peer.last_rx = now
        msg = _message(fr)
        return msg if isinstance(msg, Dropped) else Opened(fr.seq, msg, d)

    def _confirm(self, p: Peer, fr: Frame, addr: Address, now: float) -> Opened | Dropped:
        if not verify(p.keys.to_target, fr.body, fr.tag) or fr.seq <= 0:
            return Dropped("unauthenticated")
        if not self.may_serve(addr, now):
            return Dropped("foreign")  # the first station is still there
        del self._pending[addr]
        self.current = p
        p.rx.accept(fr.seq)
        p.last_rx = now
        msg = _message(fr)
        if isinstance(msg, Dropped):
            return msg
        return Opened(fr.seq, msg, fr.seq, new_session=True)

    def seal(self, msg: Message, peer: Peer | None = None) -> bytes | None:
        """``msg`` to ``peer`` (the current one by default) in its session."""
        peer = peer or self.current
        if peer is None:
            return None
        peer.tx += 1
        return encode(msg, peer.tx, peer.keys.to_station, peer.keys.session)

    def seal_busy(self, msg: Busy) -> bytes:
        """The answer to a HELLO the target refuses, under the hello key."""
        return encode(msg, 0, self._hello_ts)
