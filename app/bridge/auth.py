"""Authentication of the robot link (PROTOCOL.md, section 2): the pre-shared key, the
keys of a session, the MAC of a datagram and the replay window.

Everything here is HMAC-SHA256 from the standard library (``hmac``, ``hashlib``),
which a Simulink or TwinCAT target has as well:

- the **pre-shared key** (PSK), 16 bytes or more, comes from a file named by the
  station's settings (``TFLEX_BRIDGE_KEY``); it is never logged, printed or sent;
- the **hello keys** authenticate the handshake's first datagrams:
  ``K_hello_st = HMAC(PSK, "tflex-bridge/2 hello station->target")`` and
  ``K_hello_ts = HMAC(PSK, "tflex-bridge/2 hello target->station")``;
- the **session keys** bind a session to fresh nonces from both sides (HKDF, RFC 5869,
  one block each): ``PRK = HMAC(N_s | N_t | session_le32, PSK)``,
  ``K_st = HMAC(PRK, "tflex-bridge/2 station->target" | 0x01)``,
  ``K_ts = HMAC(PRK, "tflex-bridge/2 target->station" | 0x01)``;
- the **MAC** of a datagram is the first 16 bytes of ``HMAC(K, header | payload)``
  (HMAC-SHA256-128, as RFC 4868), compared in constant time;
- the **replay window** (RFC 4303's, 64 datagrams) accepts each sequence number once,
  newer than the newest or within the 64 before it.

:data:`DEV_KEY` is the **development key** for the simulator-backed virtual target
only: used when no key file is set, refused by the station for a target that does not
report itself a simulator, and by the virtual target when it serves a real plant.
"""

from __future__ import annotations

import hashlib
import hmac
import math
import os
import stat
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

KEY_ENV = "TFLEX_BRIDGE_KEY"
"""The environment variable (the station's setting ``bridge_key``) naming the key file."""
MIN_KEY_BYTES = 16
MAC_SIZE = 16
NONCE_SIZE = 16
WINDOW = 64

DEV_KEY_TEXT = "tflex-bridge/2 development key: simulation targets only, never the robot"
DEV_KEY = hashlib.sha256(DEV_KEY_TEXT.encode()).digest()
"""The development key: public (it is in this file), hence for simulation only."""

_HELLO_ST = b"tflex-bridge/2 hello station->target"
_HELLO_TS = b"tflex-bridge/2 hello target->station"
_ST = b"tflex-bridge/2 station->target"
_TS = b"tflex-bridge/2 target->station"
_KEY_ID = b"tflex-bridge/2 key id"


class BridgeKeyError(ValueError):
    """A key file that cannot be used (the message never shows its content)."""


@dataclass(frozen=True, slots=True)
class BridgeKey:
    """The pre-shared key. Its repr names where it came from and a key id (an HMAC of
    the key, so that both ends can be compared by eye), never the key."""

    secret: bytes = field(repr=False)
    source: str
    dev: bool = False

    def __post_init__(self) -> None:
        if len(self.secret) < MIN_KEY_BYTES:
            raise BridgeKeyError(f"the bridge key has {len(self.secret)} bytes, at least 16")

    @property
    def key_id(self) -> str:
        return hmac.digest(self.secret, _KEY_ID, "sha256")[:4].hex()

    def __repr__(self) -> str:
        return f"BridgeKey({self.source}, id {self.key_id})"

    __str__ = __repr__


DEVELOPMENT_KEY = BridgeKey(DEV_KEY, "the development key (simulation targets only)", dev=True)


def read_key_file(path: str | os.PathLike[str]) -> BridgeKey:
    """The key in ``path``: at least 32 hex digits (16 bytes; whitespace ignored), e.g.
    written by ``python -c "import secrets; print(secrets.token_hex(32))"``. A file that
    others than its owner and group may read is refused."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        text = p.read_text(encoding="ascii", errors="strict")
    except (OSError, UnicodeDecodeError) as e:
        raise BridgeKeyError(f"bridge key file {p}: cannot read it ({type(e).__name__})") from None
    if not stat.S_ISREG(mode):
        raise BridgeKeyError(f"bridge key file {p}: not a regular file")
    if mode & (stat.S_IROTH | stat.S_IWOTH):
        raise BridgeKeyError(f"bridge key file {p}: readable by others (chmod 600 or 640)")
    digits = "".join(text.split())
    try:
        secret = bytes.fromhex(digits)
    except ValueError:
        raise BridgeKeyError(f"bridge key file {p}: not hex digits") from None
    if len(secret) < MIN_KEY_BYTES:
        raise BridgeKeyError(f"bridge key file {p}: {len(secret)} bytes, at least 16")
    return BridgeKey(secret, f"file {p}")


def load_key(
    path: str | os.PathLike[str] | None = None, env: Mapping[str, str] | None = None
) -> BridgeKey:
    """The key from ``path``, else from the file ``TFLEX_BRIDGE_KEY`` names, else the
    development key (which only a simulation target accepts)."""
    name = path if path is not None else (os.environ if env is None else env).get(KEY_ENV)
    if name is None or str(name) == "":
        return DEVELOPMENT_KEY
    return read_key_file(name)


# ------------------------------------------------------------------------------ keys


def _hmac(key: bytes, data: bytes) -> bytes:
    return hmac.digest(key, data, "sha256")


def hello_keys(key: BridgeKey) -> tuple[bytes, bytes]:
    """``(K_hello_st, K_hello_ts)``."""
    return _hmac(key.secret, _HELLO_ST), _hmac(key.secret, _HELLO_TS)


@dataclass(frozen=True, slots=True)
class SessionKeys:
    session: int
    to_target: bytes = field(repr=False)
    to_station: bytes = field(repr=False)


def session_keys(key: BridgeKey, n_station: bytes, n_target: bytes, session: int) -> SessionKeys:
    """The keys of session ``session`` between the nonces ``n_station`` and ``n_target``."""
    prk = _hmac(n_station + n_target + session.to_bytes(4, "little"), key.secret)
    return SessionKeys(session, _hmac(prk, _ST + b"\x01"), _hmac(prk, _TS + b"\x01"))


def mac(key: bytes, data: bytes | memoryview) -> bytes:
    """HMAC-SHA256-128 of ``data``."""
    return hmac.digest(key, data, "sha256")[:MAC_SIZE]


def verify(key: bytes, data: bytes | memoryview, tag: bytes | memoryview) -> bool:
    """Whether ``tag`` is the MAC of ``data`` (constant time)."""
    return hmac.compare_digest(hmac.digest(key, data, "sha256")[:MAC_SIZE], tag)


# --------------------------------------------------------------------- replay window


class ReplayWindow:
    """Sequence numbers seen, RFC 4303 style: the newest, and a bit for each of the
    ``WINDOW`` before it. Sequence numbers start at 1; 0 is never valid."""

    __slots__ = ("hi", "mask")

    def __init__(self) -> None:
        self.hi = 0
        self.mask = 0

    def check(self, seq: int) -> int:
        """How far ``seq`` moves the newest on (> 0), 0 if it is an unseen one within the
        window (reordered), -1 if already seen, -2 if older than the window (or 0)."""
        if seq <= 0:
            return -2
        if seq > self.hi:
            return seq - self.hi
        back = self.hi - seq
        if back >= WINDOW:
            return -2
        return -1 if self.mask >> back & 1 else 0

    def accept(self, seq: int) -> None:
        """Mark ``seq`` seen (after its MAC checked out and :meth:`check` allowed it)."""
        if seq > self.hi:
            d = seq - self.hi
            self.mask = ((self.mask << d) | 1) & ((1 << WINDOW) - 1) if d < WINDOW else 1
            self.hi = seq
        else:
            self.mask |= 1 << (self.hi - seq)


class DropRun:
    """A run of dropped datagrams: ``count`` of them within ``window`` s (a warning
    while it lasts: an attack, or a link or peer that garbles its datagrams)."""

    def __init__(self, count: int = 20, window: float = 1.0) -> None:
        self.window = window
        self._times: deque[float] = deque(maxlen=count)

    def note(self, now: float) -> None:
        self._times.append(now)

    def active(self, now: float) -> bool:
        t = self._times
        return len(t) == t.maxlen and now - t[0] <= self.window

    def in_window(self, now: float) -> int:
        return sum(1 for x in self._times if now - x <= self.window)

    def last(self) -> float:
        return self._times[-1] if self._times else -math.inf
