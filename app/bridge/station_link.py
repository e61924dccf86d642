"""The station's end of the robot link: its socket, its session, its accounting.

:class:`StationLink` sends messages in the current session and HELLOs under the hello
key, and receives datagrams: what does not come from the target's address, or fails the
session's checks (app.bridge.session), is dropped and counted (app.bridge.link) and
changes nothing. The handshake (app.bridge.handshake) and the plant (app.bridge.client)
both run on it; it knows nothing of what the messages mean but the session's own rules.
"""

from __future__ import annotations

import threading
from collections.abc import Callable

from app.bridge.auth import BridgeKey, load_key
from app.bridge.clock import Address, Clock
from app.bridge.link import LinkAccount
from app.bridge.protocol import Heartbeat, Message, Spec
from app.bridge.session import Dropped, Opened, StationSession
from app.bridge.udp import StationSocket, resolve, route_source

RECEIVE_LIMIT = 256
"""Datagrams one receive hands on at most."""

Handler = Callable[[bytes, Address, int], None]
"""What takes a datagram: its bytes, its sender, its arrival (ns on the clock)."""

DEV_KEY_REFUSAL = (
    "it is not a simulator, and the development key is for simulation targets only: set "
    "TFLEX_BRIDGE_KEY to the link's key file"
)


class StationLink:
    """A UDP socket to ``target`` (bound to ``local``, else to the interface that reaches
    the target) with a session under ``key`` (None: app.bridge.auth.load_key's);
    ``t_open`` is when it opened (the station's time is counted from it).
    ``confirm_state`` is the HEARTBEAT state that confirms a new session (1: the
    station enables the target)."""

    def __init__(
        self,
        target: tuple[str, int],
        local: tuple[str, int] | None,
        key: BridgeKey | None,
        clock: Clock,
        confirm_state: int,
    ) -> None:
        self.clock = clock
        self.target = resolve(target)
        self.key = key or load_key()
        self.session = StationSession(self.key)
        self.udp = StationSocket(local or (route_source(self.target), 0), clock)
        self.io = threading.RLock()
        """Sends and the plan: the loop's thread and the re-sending one."""
        self.account = LinkAccount()
        self.confirm_state = confirm_state
        self.t_open = clock.now()
        self.last_hello = float("-inf")

    @property
    def address(self) -> Address:
        return self.udp.address

    def station_time(self) -> float:
        return self.clock.now() - self.t_open

    # ------------------------------------------------------------------ sending

    def send(self, msg: Message) -> None:
        """``msg`` in the current session (nothing before the first SPEC)."""
        with self.io:
            sealed = self.session.seal(msg)
            if sealed is None or not self.udp.send(sealed[1], self.target):
                return
            seq = sealed[0] & 0xFFFFFFFF  # what a batch's ack_seq carries
            self.account.sent(seq, self.clock.ns())

    def hello(self, now: float) -> None:
        """A HELLO with a fresh nonce: a new session offered (the target answers SPEC)."""
        self.last_hello = now
        with self.io:
            if self.udp.send(self.session.hello(self.station_time()), self.target):
                self.account.counters.datagrams_out += 1

    # ---------------------------------------------------------------- receiving

    def receive(
        self,
        deadline: float,
        handle: Handler,
        done: Callable[[], bool],
        limit: int = RECEIVE_LIMIT,
    ) -> int:
        """Hand datagrams to ``handle`` until ``deadline`` (monotonic; 0: only what is
        waiting), at most ``limit``; return early, once none is waiting, if ``done()``.
        Returns how many were handed (``limit``: more may be waiting)."""
        handled = 0
        while handled < limit:
            got = self.udp.recv()
            if got is None:
                if done():
                    return handled
                rem = deadline - self.clock.now()
                if rem <= 0 or not self.udp.wait(rem):
                    return handled
                continue
            handled += 1
            handle(*got)
        return handled

    def open(self, data: bytes, addr: Address) -> Opened | None:
        """The datagram if it is the target's and passes the session's checks, else
        None (dropped and counted)."""
        c = self.account.counters
        c.datagrams_in += 1
        if addr != self.target:
            c.foreign += 1
            return None
        with self.io:  # a new session's keys, not half of them, for the re-sending thread
            got = self.session.open(data)
        if isinstance(got, Dropped):
            self.account.dropped(got, self.clock.now())
            return None
        return got

    def admit(self, got: Opened) -> None:
        """An opened datagram in a session (all but BUSY): counted for loss and
        reordering; the SPEC of a new session confirmed at once (the target serves the
        station in it from its first datagram), the old one's sequence numbers forgotten."""
        self.account.opened(got)
        if got.new_session:
            self.account.new_session()
            self.send(Heartbeat(self.station_time(), self.confirm_state))

    def refuses(self, msg: Spec) -> str | None:
        """Why the station cannot take the target of ``msg``, leaving its session (the
        development key with a target that is not a simulator), or None."""
        if self.key.dev and not msg.simulated:
            self.session.forget()
            return DEV_KEY_REFUSAL
        return None

    def close(self) -> None:
        self.udp.close()
