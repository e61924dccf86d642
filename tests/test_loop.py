"""The station loop on the lumped plant, paced one tick at a time as at the booth."""

from __future__ import annotations

from app.bounce.bouncer import Impact
from app.station.loop import build_loop


def _run(loop, ticks: int) -> tuple[list[str], int]:  # type: ignore[no-untyped-def]
    faults: list[str] = []
    impacts = 0
    for _ in range(ticks):
        tick = loop.step()
        faults += [f.code for f in tick.faults]
        impacts += sum(isinstance(e, Impact) for e in tick.events)
    return faults, impacts


def test_bounces_again_after_stop_and_reset_without_limit_faults() -> None:
    """A reset restarts the plant's clock; the controller must start afresh with it
    (plans on the old clock made every new plan jump and be rate-limited)."""
    loop = build_loop("lumped")
    try:
        loop.set_reference(0.5)
        loop.arm(0.75)
        assert loop.drop()
        faults, impacts = _run(loop, 2500)
        assert impacts >= 2
        assert not [f for f in faults if f.startswith("limit.")]
        loop.stop()
        _run(loop, 300)
        loop.reset()
        assert loop.t == 0.0
        loop.arm(0.75)
        assert loop.drop()
        faults, impacts = _run(loop, 2500)
        assert impacts >= 2
        assert not [f for f in faults if f.startswith("limit.")], faults
    finally:
        loop.plant.close()
