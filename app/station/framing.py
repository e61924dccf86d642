"""Framed messages over the socket pair between the server and its loop process.

A message is a pickled object behind its length (4 bytes, network order). The loop
process writes without blocking (:class:`Outbox`: whole frames queue, the socket takes
what it can each tick, the oldest not yet started are dropped past ``PENDING_CAP``);
either side reads with :class:`Inbox`.
"""

from __future__ import annotations

import pickle
import socket
import struct
from collections import deque
from typing import Any

HEADER = struct.Struct("!I")
PENDING_CAP = 1 << 20
"""Bytes of answers the child keeps for a parent that does not read (frozen): beyond
it, answers not yet started are dropped; the loop never waits for the server. Frames go
through the ring, which drops what does not fit in the same way."""


def frame(obj: object) -> bytes:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    return HEADER.pack(len(data)) + data


class Outbox:
    """Non-blocking framed writer: whole frames queue, the socket takes what it can."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.frames: deque[bytes] = deque()
        self.offset = 0  # bytes of frames[0] already written
        self.size = 0
        self.dropped = 0

    def put(self, obj: object) -> None:
        f = frame(obj)
        self.frames.append(f)
        self.size += len(f)
        while self.size > PENDING_CAP and len(self.frames) > 2:
            old = self.frames[1]  # frames[0] may be half written: keep it
            del self.frames[1]
            self.size -= len(old)
            self.dropped += 1

    def flush(self) -> None:
        while self.frames:
            head = self.frames[0]
            try:
                n = self.sock.send(memoryview(head)[self.offset :])
            except BlockingIOError:
                return
            self.offset += n
            if self.offset < len(head):
                return
            self.frames.popleft()
            self.size -= len(head)
            self.offset = 0


class Inbox:
    """Framed reader over a socket (blocking or not)."""

    def __init__(self, sock: socket.socket) -> None:
        self.sock = sock
        self.buf = bytearray()
        self.eof = False

    def _parse(self) -> list[Any]:
        out = []
        while len(self.buf) >= HEADER.size:
            (n,) = HEADER.unpack_from(self.buf)
            if len(self.buf) < HEADER.size + n:
                break
            out.append(pickle.loads(bytes(self.buf[HEADER.size : HEADER.size + n])))
            del self.buf[: HEADER.size + n]
        return out

    def read_available(self) -> list[Any]:
        while True:
            try:
                chunk = self.sock.recv(1 << 16)
            except BlockingIOError:
                break
            if not chunk:
                self.eof = True
                break
            self.buf += chunk
        return self._parse()

    def read_once(self) -> list[Any]:
        """One receive (the socket is readable), then the complete messages."""
        chunk = self.sock.recv(1 << 16)
        if not chunk:
            self.eof = True
        self.buf += chunk
        return self._parse()

    def read_blocking(self) -> list[Any]:
        while True:
            out = self._parse()
            if out:
                return out
            chunk = self.sock.recv(1 << 16)
            if not chunk:
                self.eof = True
                return []
            self.buf += chunk
