"""The station's UDP socket to the target: opening it, and reading one datagram with
the kernel's receive timestamp."""

from __future__ import annotations

import contextlib
import socket
import struct

from app.bridge.clock import Address, Clock
from app.bridge.protocol import MAX_DATAGRAM

# Linux: SO_TIMESTAMPNS (kernel receive time, CLOCK_REALTIME); Python does not export it.
_SO_TIMESTAMPNS = 35


class BridgeError(RuntimeError):
    """The bridge could not be set up (no target answering, bad address)."""


def resolve(addr: tuple[str, int], what: str = "target") -> Address:
    """``(host, port)`` -> ``(IPv4 address, port)``, with an error naming what is wrong."""
    host, port = addr
    if not 0 < int(port) < 65536:
        raise BridgeError(f"{what} port {port}: must be 1..65535")
    try:
        info = socket.getaddrinfo(host, int(port), socket.AF_INET, socket.SOCK_DGRAM)
    except socket.gaierror as e:
        raise BridgeError(f"{what} host {host!r}: {e}") from e
    ip, p = info[0][4][:2]
    return str(ip), int(p)


def route_source(target: Address) -> str:
    """The address of the interface the kernel sends to ``target`` from (the station's
    socket binds to it, not to every interface): a UDP socket's connect sends nothing."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(target)
        except OSError as e:
            raise BridgeError(f"no route to the target {target[0]}:{target[1]}: {e}") from e
        return str(s.getsockname()[0])


class StationSocket:
    """A non-blocking UDP socket bound to ``local``, with kernel receive timestamps where
    the clock is the wall clock they are taken on."""

    def __init__(self, local: tuple[str, int], clock: Clock) -> None:
        self.clock = clock
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self.sock.bind(local)
        except OSError as e:
            self.sock.close()
            raise BridgeError(f"cannot bind the bridge socket to {local}: {e}") from e
        self.sock.setblocking(False)
        with contextlib.suppress(OSError):
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.kernel_ts = False
        if clock.kernel_stamps:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, _SO_TIMESTAMPNS, 1)
                self.kernel_ts = True
            except OSError:
                pass
        h, p = self.sock.getsockname()[:2]
        self.address: Address = (str(h), int(p))

    def send(self, data: bytes, to: Address) -> bool:
        try:
            self.sock.sendto(data, to)
        except OSError:
            return False  # buffer full / network down: the watchdogs on both ends see it
        self.clock.sent(to)
        return True

    def recv(self) -> tuple[bytes, Address, int] | None:
        """One datagram waiting: bytes, sender, arrival (ns on ``clock.ns``); or None."""
        try:
            if self.kernel_ts:
                data, anc, _, addr = self.sock.recvmsg(MAX_DATAGRAM + 64, 64)
                arrival = 0
                for level, kind, cdata in anc:
                    if level == socket.SOL_SOCKET and kind == _SO_TIMESTAMPNS:
                        sec, nsec = struct.unpack("qq", cdata[:16])
                        arrival = sec * 1_000_000_000 + nsec
                arrival = arrival or self.clock.ns()
            else:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM + 64)
                arrival = self.clock.ns()
        except OSError:  # nothing waiting (BlockingIOError), interrupted, closed
            return None
        self.clock.received(self.address)
        return data, (str(addr[0]), int(addr[1])), arrival

    def wait(self, timeout: float) -> bool:
        return self.clock.wait(self.sock, timeout)

    def close(self) -> None:
        self.sock.close()
