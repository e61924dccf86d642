"""The station's handshake (PROTOCOL.md, section 4): HELLO until the target's SPEC.

:func:`introduce` sends a HELLO every ``hello_interval`` on a :class:`StationLink` and
takes what answers: the SPEC of a new session (confirmed at once by the link), or a
refusal (BUSY: the target serves another station; a target that is not a simulator,
for the development key). What the target said of itself is an :class:`Introduction`;
the datagrams of the new session that arrived with the SPEC are kept in it, in order,
for the plant to take first.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from app.bridge.clock import Address
from app.bridge.config import BridgeConfig
from app.bridge.protocol import Busy, Spec
from app.bridge.session import Opened
from app.bridge.station_link import StationLink
from app.bridge.udp import BridgeError
from app.plant import PlantSpec

SERVES_ANOTHER = "it serves another station (until that one disables it or falls silent)"
"""Why a target answers BUSY."""


@dataclass(slots=True)
class Introduction:
    """The target's SPEC, and the datagrams that came after it (opened and counted,
    with their arrival in ns), which the plant handles first."""

    spec: PlantSpec
    boot: int
    target_time: float
    simulated: bool
    early: list[tuple[Opened, int]] = field(default_factory=list)


class _Handshake:
    """The receiving side of the handshake: the first SPEC, or the reason there is none."""

    def __init__(self, link: StationLink) -> None:
        self.link = link
        self.spec: Spec | None = None
        self.refusal: str | None = None
        self.early: list[tuple[Opened, int]] = []

    def done(self) -> bool:
        return self.spec is not None or self.refusal is not None

    def on_datagram(self, data: bytes, addr: Address, arrival: int) -> None:
        got = self.link.open(data, addr)
        if got is None:
            return
        msg = got.message
        if not isinstance(msg, Busy):
            self.link.admit(got)
        if self.spec is None and isinstance(msg, Busy):
            self.refusal = SERVES_ANOTHER
        elif self.spec is None and isinstance(msg, Spec):
            refusal = self.link.refuses(msg)
            if refusal is None:
                self.spec = msg
            else:
                self.refusal = refusal
        else:
            self.early.append((got, arrival))


def introduce(link: StationLink, config: BridgeConfig) -> Introduction:
    """HELLO every ``hello_interval`` (the first is sent already) until the target's SPEC
    comes, for ``hello_timeout`` from the link's opening. Raises :class:`BridgeError`,
    the link closed, if the target refuses or does not answer."""
    hs = _Handshake(link)
    deadline = link.t_open + config.hello_timeout
    h, p = link.target
    while hs.spec is None:
        t = link.clock.now()
        if hs.refusal is not None:
            link.close()
            raise BridgeError(f"the target at {h}:{p}: {hs.refusal}")
        if t >= deadline:
            link.close()
            raise BridgeError(
                f"no SPEC from the target at {h}:{p} within {config.hello_timeout:g} s "
                f"(a target with another key does not answer: {link.key!r})"
            )
        if t - link.last_hello >= config.hello_interval:
            link.hello(t)
        link.receive(min(deadline, t + config.hello_interval), hs.on_datagram, hs.done)
    msg = hs.spec
    return Introduction(msg.spec, msg.boot, msg.target_time, msg.simulated, hs.early)
