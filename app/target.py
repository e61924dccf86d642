"""``tflex target``: a simulator served over the bridge protocol (app.bridge.target), the
plant built by the registry (app.plants): a composition root above both.

The link's key comes from the file ``TFLEX_BRIDGE_KEY`` names, as at the station; with
none set, the development key (public, simulation targets only: every simulator here
is one). The key itself is never printed: only where it came from and its id.
"""

from __future__ import annotations

import contextlib
import dataclasses
import signal
import sys
from collections.abc import Callable
from typing import Any

from app.bridge.auth import BridgeKeyError, load_key
from app.bridge.target import DEFAULT_PORT, TargetConfig, VirtualTarget
from app.plants import SIMULATORS, canonical, make_plant


def serve_target(
    plant_name: str = "hexapod",
    host: str = "127.0.0.1",
    port: int = DEFAULT_PORT,
    *,
    plant_params: dict[str, Any] | None = None,
    realtime_priority: int | None = None,
    duration: float | None = None,
    config: TargetConfig | None = None,
    log: Callable[[str], None] | None = None,
) -> int:
    """``tflex target``: serve a simulator over the bridge protocol until Ctrl-C (or for
    ``duration`` s). Returns the process exit code."""
    say = log or (lambda s: print(s, file=sys.stderr, flush=True))
    try:
        key = load_key()
    except BridgeKeyError as e:
        say(f"tflex target: {e}")
        return 1
    try:
        plant = make_plant(canonical(plant_name, SIMULATORS), plant_params, lookahead=False)
    except ValueError as e:
        say(f"tflex target: {e}")
        return 2
    try:
        cfg = config or TargetConfig()
        if realtime_priority is not None:
            cfg = dataclasses.replace(cfg, realtime_priority=realtime_priority)
        target = VirtualTarget(plant, host, port, config=cfg, key=key)
    except OSError as e:
        plant.close()
        say(f"tflex target: cannot listen on {host}:{port}: {e}")
        return 1
    with contextlib.suppress(ValueError):  # only the main thread may set handlers
        signal.signal(signal.SIGTERM, lambda *_: target._stop.set())  # systemd's stop
    h, p = target.address
    say(
        f"tflex target: {plant.spec.name} ({plant_name}) on udp://{h}:{p}, "
        f"tick {plant.spec.tick * 1e3:g} ms, boot {target.boot:#010x}, key: {key!r}"
    )
    try:
        target.run(duration)
    except KeyboardInterrupt:
        pass
    finally:
        s = target.stats()
        target.stop()
        plant.close()
        say(
            f"tflex target: stopped after {s.ticks} ticks, {s.overruns} overruns, "
            f"{s.timeouts} setpoint timeouts, {s.setpoints_late} late setpoints, "
            f"{s.garbage} garbage, {s.unauthenticated} unauthenticated, {s.replayed} replayed, "
            f"{s.foreign} foreign"
        )
    return 0
