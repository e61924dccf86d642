"""A single-producer, single-consumer byte ring in shared memory: the loop process's
frames to the server process without a system call on the loop's side.

Why: a frame sent over the socket pair cost the loop 60-100 us a publish tick on this
machine (the send, its buffer accounting), three times that with the booth's browser
running; copying it into shared memory costs a few microseconds. The server reads the
ring when it polls (every few milliseconds), so the loop never wakes it.

Layout of the shared file (``os.memfd_create``, passed to the loop process as an fd)::

    [0:8)    write position (u64, bytes ever written; only the producer stores it)
    [8:16)   read position  (u64, bytes ever read; only the consumer stores it)
    [64:64+C) the data, C a power of two; a record is [u32 length][u32 crc32][bytes]
             and wraps around the end of the data region

A record whose CRC does not match yet (a weakly ordered CPU showed the new write
position before the bytes) is left for the next read. A record that does not fit in
the free space is dropped and counted (the consumer is not reading: it is frozen or
gone); the producer never waits.
"""

from __future__ import annotations

import mmap
import os
import struct
import zlib

_POS = struct.Struct("<Q")
_REC = struct.Struct("<II")
_DATA = 64


class FrameRing:
    """One end of the ring; ``create`` makes it, ``attach`` opens it in the other
    process from its file descriptor."""

    def __init__(self, fd: int, capacity: int) -> None:
        if capacity <= 0 or capacity & (capacity - 1):
            raise ValueError(f"ring capacity must be a power of two, got {capacity}")
        self.fd = fd
        self.capacity = capacity
        self._mask = capacity - 1
        self._map = mmap.mmap(fd, _DATA + capacity)
        self._view = memoryview(self._map)
        self._data = self._view[_DATA:]
        self.dropped = 0
        """Records the producer could not place (the consumer did not keep up)."""

    @classmethod
    def create(cls, capacity: int = 1 << 22) -> FrameRing:
        fd = os.memfd_create("tflex-frames", 0)
        os.ftruncate(fd, _DATA + capacity)
        return cls(fd, capacity)

    @classmethod
    def attach(cls, fd: int) -> FrameRing:
        return cls(fd, os.fstat(fd).st_size - _DATA)

    def _pos(self, offset: int) -> int:
        return int(_POS.unpack_from(self._map, offset)[0])

    def _copy_in(self, at: int, data: bytes | memoryview) -> None:
        i = at & self._mask
        n = len(data)
        first = min(n, self.capacity - i)
        self._data[i : i + first] = data[:first]
        if first < n:
            self._data[: n - first] = data[first:]

    def _copy_out(self, at: int, n: int) -> bytes:
        i = at & self._mask
        first = min(n, self.capacity - i)
        if first == n:
            return bytes(self._data[i : i + n])
        return bytes(self._data[i:]) + bytes(self._data[: n - first])

    # ---- producer --------------------------------------------------------------
    def put(self, data: bytes) -> bool:
        """Append one record; False (and counted in ``dropped``) when it does not fit."""
        need = _REC.size + len(data)
        w = self._pos(0)
        if need > self.capacity - (w - self._pos(8)):
            self.dropped += 1
            return False
        self._copy_in(w, _REC.pack(len(data), zlib.crc32(data)))
        self._copy_in(w + _REC.size, data)
        _POS.pack_into(self._map, 0, w + need)  # published last
        return True

    # ---- consumer --------------------------------------------------------------
    def take(self) -> list[bytes]:
        """Every complete record written since the last call, oldest first."""
        r = self._pos(8)
        w = self._pos(0)
        out = []
        while w - r >= _REC.size:
            n, crc = _REC.unpack(self._copy_out(r, _REC.size))
            if w - r < _REC.size + n:
                break
            data = self._copy_out(r + _REC.size, n)
            if zlib.crc32(data) != crc:
                break  # not all of it visible yet: the next call takes it
            out.append(data)
            r += _REC.size + n
        _POS.pack_into(self._map, 8, r)
        return out

    def close(self) -> None:
        self._data.release()
        self._view.release()
        self._map.close()
        os.close(self.fd)
