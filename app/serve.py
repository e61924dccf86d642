"""``tflex serve``: the booth station. FastAPI (kiosk, operator page, API, docs) on one
port, the viser scene on another, the control loop in its own thread.

:func:`build_station` wires the parts without starting anything (tests and the benchmark
use it); :func:`serve` builds, prints the addresses, the PIN and the settings, and runs.
"""

from __future__ import annotations

import contextlib
import gc
import socket
import sys
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import uvicorn
import viser
from fastapi import FastAPI

from app.api import create_app
from app.api.connections import ConnectionBook, protocol_for, raise_fd_limit
from app.plant import PlantSpec
from app.realtime import process_scheduling
from app.scene import HexapodShape, PlateShape, StationScene
from app.station.attract import AttractPlan
from app.station.contracts import RuntimeView, StationLoop
from app.station.process import LoopProcess
from app.station.runtime import StationRuntime
from app.station.settings import PlantName, StationSettings

WS_MAX_BYTES = 65536
EXIT_USAGE = 2
"""Exit status for bad input (a busy port, a bad target), as the ``tflex`` command's."""
"""Largest WebSocket message a client may send (uvicorn's default is 16 MB)."""
GIL_SWITCH_INTERVAL_S = 0.0005
"""Python hands the GIL over every 5 ms by default: a loop thread waiting for it would
miss 1 ms deadlines. 0.5 ms bounds that wait (stack-notes: a 1 kHz loop beside FastAPI)."""


@dataclass
class Station:
    """The station's parts, built and not yet started; ``app``'s lifespan starts the
    loop thread and the scene, ``viser_server`` is already listening."""

    settings: StationSettings
    app: FastAPI
    runtime: RuntimeView
    scene: StationScene
    viser_server: viser.ViserServer
    pin: str
    pin_generated: bool


def _shape(plant: str) -> PlateShape | HexapodShape:
    if plant in ("hexapod", "bridge"):
        return HexapodShape()
    from sim.lumped import LumpedParams

    p = LumpedParams()
    return PlateShape(p.L_p, p.w_p, p.t_p)


def _attract(settings: StationSettings) -> AttractPlan | None:
    if not settings.attract:
        return None
    period = settings.period_for(settings.plant)
    return AttractPlan(
        idle_ticks=round(settings.attract_idle_s / period),
        run_ticks=round(settings.attract_run_s / period),
        quiet_ticks=round(60.0 / period),  # an operator's minute without attract mode
    )


def _check_period(settings: StationSettings, spec: PlantSpec) -> None:
    period = settings.period_for(settings.plant)
    if spec.lookahead:
        ticks = period / spec.tick
        if abs(ticks - round(ticks)) > 1e-9 or round(ticks) < 1:
            raise ValueError(
                f"loop period {period} s is not a whole number of the plant's {spec.tick} s"
            )
        return
    if abs(period - spec.tick) > 1e-12:
        raise ValueError(
            f"loop period {period} s differs from the plant's sample time "
            f"{spec.tick} s: a paced simulator advances one sample a tick, so they must match"
        )


def build_station(
    settings: StationSettings, attract: AttractPlan | None = None, **loop_kwargs: Any
) -> Station:
    """The control loop on the plant named in ``settings`` (``build_loop``), in a process
    of its own (``loop_process``, the default) or in a thread of this one; then the
    viser scene and the app. Nothing is started. ``attract`` replaces the settings'
    attract plan (tests: a short wait)."""
    if settings.plant == "bridge":
        if not settings.target:
            raise ValueError("the bridge plant needs the robot's target: --target HOST:PORT")
        params = dict(loop_kwargs.pop("plant_params", None) or {})
        params.setdefault("target", settings.target)
        if settings.bridge_key:
            params.setdefault("key_file", settings.bridge_key)  # read by the bridge plant
        loop_kwargs["plant_params"] = params
    if settings.plant == "hexapod":
        loop_kwargs.setdefault("pace", settings.sim_batch_s)
    if settings.loop_process:
        proc = LoopProcess(
            settings.plant,
            period_s=settings.period_for(settings.plant),
            realtime=settings.realtime,
            realtime_priority=settings.realtime_priority,
            cpu_idle_poll=settings.realtime and settings.cpu_idle_poll,
            attract=attract if attract is not None else _attract(settings),
            loop_kwargs=loop_kwargs,
            recording=settings.recording_plan(),
        )
        try:
            _check_period(settings, proc.spec)
        except ValueError:
            proc.close()
            raise
        return _with_scene_and_app(settings, proc)
    from app.station.loop import build_loop

    loop = build_loop(settings.plant, **loop_kwargs)
    return assemble_station(
        settings, loop, loop.plant.spec, on_close=loop.plant.close, attract=attract
    )


def assemble_station(
    settings: StationSettings,
    loop: StationLoop,
    spec: PlantSpec,
    on_close: Callable[[], None] | None = None,
    attract: AttractPlan | None = None,
) -> Station:
    """A runtime thread in this process around a built loop, the scene and the app;
    ``attract`` replaces the settings' attract plan (tests: a short wait)."""
    _check_period(settings, spec)
    runtime = StationRuntime(
        loop,
        spec,
        period_s=settings.period_for(settings.plant),
        realtime=settings.realtime,
        realtime_priority=settings.realtime_priority,
        cpu_idle_poll=settings.realtime and settings.cpu_idle_poll,
        attract=attract if attract is not None else _attract(settings),
        on_close=on_close,
        recording=settings.recording_plan(),
    )
    return _with_scene_and_app(settings, runtime)


def _with_scene_and_app(settings: StationSettings, runtime: RuntimeView) -> Station:
    server = viser.ViserServer(host=settings.scene_host, port=settings.viser_port, verbose=False)
    scene = StationScene(server, runtime, _shape(settings.plant), settings.scene_hz)
    pin, generated = settings.resolved_pin()
    app = create_app(settings, runtime, pin=pin, viser_port=server.get_port(), scene=scene)
    return Station(settings, app, runtime, scene, server, pin, generated)


def _shown_host(host: str) -> str:
    if host in ("0.0.0.0", "::", ""):
        return host_addresses()[0]
    return host


def host_addresses() -> list[str]:
    """The host's IPv4 addresses a tablet can use: the one the default route leaves from
    first, then the others the host name resolves to; 127.0.0.1 when it has none."""
    found: list[str] = []
    with contextlib.suppress(OSError), socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect(("192.0.2.1", 9))  # TEST-NET-1: no datagram is sent, a route is chosen
        found.append(str(s.getsockname()[0]))
    with contextlib.suppress(OSError):
        for info in socket.getaddrinfo(socket.gethostname(), None, socket.AF_INET):
            found.append(str(info[4][0]))
    out = [a for a in dict.fromkeys(found) if not a.startswith("127.") and a != "0.0.0.0"]
    return out or ["127.0.0.1"]


def _port_busy(host: str, port: int) -> bool:
    """Whether ``port`` on ``host`` cannot be listened on now (as uvicorn and viser
    would: SO_REUSEADDR, so a port in TIME_WAIT is free)."""
    if port == 0:
        return False
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((host, port))
        except OSError:
            return True
    return False


def check_target(target: str) -> str | None:
    """What is wrong with a bridge target ``HOST:PORT`` (None: nothing)."""
    host, sep, port_text = target.rpartition(":")
    if not sep or not host:
        return f"--target {target!r}: expected HOST:PORT of the robot's target, e.g. 10.0.0.2:5005"
    if not port_text.isdigit() or not 1 <= int(port_text) <= 65535:
        return f"--target {target!r}: the port must be a number from 1 to 65535"
    try:
        socket.getaddrinfo(host.strip("[]"), int(port_text), type=socket.SOCK_DGRAM)
    except OSError:
        return f"--target {target!r}: the host {host!r} cannot be resolved"
    return None


def preflight(settings: StationSettings) -> str | None:
    """Before anything is built or printed: what would stop the station from serving,
    in one line (a busy port, a bridge without a usable target), else None."""
    if settings.plant == "bridge":
        if not settings.target:
            return "--plant bridge needs the robot's target: --target HOST:PORT"
        if (why := check_target(settings.target)) is not None:
            return why
    ports = [("the API and pages", "--port", settings.host, settings.port)]
    ports.append(("the 3D scene", "--viser-port", settings.scene_host, settings.viser_port))
    for what, flag, host, port in ports:
        if _port_busy(host, port):
            return (
                f"port {port} ({what}) is already in use on {host}: stop what uses it "
                f"or choose another with {flag}"
            )
    return None


def prepare_server_process(settings: StationSettings) -> None:
    """Before serving: hand the GIL over every 0.5 ms (with the loop in this process its
    1 ms deadlines need it; without, the telemetry coroutine still shares the GIL with
    viser's thread, the scene thread and the loop reader, and waits at most that long);
    then move everything built so far out of the collector's reach (gc.freeze), so that
    full collections stay short while the station runs."""
    sys.setswitchinterval(GIL_SWITCH_INTERVAL_S)
    gc.collect()
    gc.freeze()


def apply_process_nice(settings: StationSettings) -> str:
    """Set the server process's scheduling before its threads start (they inherit it):
    SCHED_FIFO at ``server_priority`` with ``realtime`` (below the loop, ahead of the kiosk
    browser and everything else on the booth PC), else the niceness ``process_nice``. The
    loop process (started later, inheriting it) raises itself to the loop's priority."""
    return process_scheduling(
        settings.server_priority if settings.realtime and settings.server_priority > 0 else None,
        settings.process_nice,
    )


def serve(
    plant: PlantName | None = None,
    host: str | None = None,
    port: int | None = None,
    viser_port: int | None = None,
    target: str | None = None,
    tls_cert: str | None = None,
    tls_key: str | None = None,
    record_dir: str | None = None,
) -> int:
    """Run the station until interrupted; arguments given override the settings."""
    given = {"plant": plant, "host": host, "port": port, "viser_port": viser_port}
    given["target"] = target
    given |= {"tls_cert": tls_cert, "tls_key": tls_key, "record_dir": record_dir}
    overrides: dict[str, Any] = {k: v for k, v in given.items() if v is not None}
    settings = StationSettings(**overrides)
    if (why := preflight(settings)) is not None:
        print(f"tflex serve: {why}", file=sys.stderr)
        return EXIT_USAGE
    nice = apply_process_nice(settings)
    station = build_station(settings)
    print_banner(settings, station, nice)
    prepare_server_process(settings)
    server = uvicorn.Server(http_config(station.app, settings, settings.host, settings.port))
    try:
        server.run()
    except KeyboardInterrupt:
        pass  # uvicorn re-raises the Ctrl-C it shut down on (as uvicorn.run does)
    finally:
        station.viser_server.stop()
    if not server.started:
        return 1  # uvicorn logged why (a busy port)
    print(f"loop: {station.runtime.scheduling}; {station.runtime.period_stats()}")
    sys.stdout.flush()
    del station, server
    gc.unfreeze()  # the start-up objects, frozen while serving, released before exit
    gc.collect()
    return 0


def print_banner(settings: StationSettings, station: Station, nice: str) -> None:
    """The addresses (each of the host's when it listens on all), the PIN, the settings."""
    scheme = "https" if settings.tls_cert else "http"
    hosts = host_addresses() if settings.host in ("0.0.0.0", "::", "") else [settings.host]
    vport = station.viser_server.get_port()
    print("T-Flex bouncing demo station")
    print(f"  plant     {settings.plant} ({station.runtime.spec.name})")
    for h in hosts:
        print(f"  kiosk     {scheme}://{h}:{settings.port}/kiosk")
    for h in hosts:
        print(f"  operator  {scheme}://{h}:{settings.port}/operator")
    print(f"  API docs  {scheme}://{hosts[0]}:{settings.port}/docs")
    print(f"  scene     http://{_shown_host(settings.scene_host)}:{vport}/")
    if station.pin_generated:
        print(f"  operator PIN (random, set TFLEX_OPERATOR_PIN to fix it): {station.pin}")
    else:
        print("  operator PIN from TFLEX_OPERATOR_PIN")
    print(f"  server    {nice}; loop in its own process: {settings.loop_process}")
    print("settings:")
    # the PIN has its own line above; the dump leaves it out (it would read "None")
    lines = settings.describe().splitlines()
    print("\n".join(line for line in lines if line.split()[:1] != ["operator_pin"]))
    sys.stdout.flush()


def http_config(app: FastAPI, settings: StationSettings, host: str, port: int) -> uvicorn.Config:
    """uvicorn's configuration for the station: proxy headers only from the proxies
    ``forwarded_allow_ips`` names (none by default: uvicorn would believe
    ``X-Forwarded-For`` from 127.0.0.1 and let one client pose as many); the station's
    HTTP protocol with its read deadline and connection limit (its book on
    ``app.state.connections``); small WebSocket messages (the pages send only
    acknowledgements); uvicorn's own TLS with ``tls_cert`` and ``tls_key``."""
    raise_fd_limit()
    book = ConnectionBook(settings.max_connections, settings.request_timeout_s)
    app.state.connections = book
    proxies = settings.forwarded_allow_ips.strip()
    return uvicorn.Config(
        app,
        host=host,
        port=port,
        log_level="warning",
        http=protocol_for(book),
        proxy_headers=bool(proxies),
        forwarded_allow_ips=proxies,
        timeout_keep_alive=settings.keepalive_timeout_s,
        ws_max_size=WS_MAX_BYTES,
        ssl_certfile=settings.tls_cert,
        ssl_keyfile=settings.tls_key,
    )


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


class BackgroundServer:
    """A station's app served by uvicorn in a thread (tests, the benchmark)."""

    def __init__(self, station: Station, host: str = "127.0.0.1", port: int = 0) -> None:
        import threading

        self.station = station
        self.host = host
        self.port = port or free_port(host)
        config = http_config(station.app, station.settings, host, self.port)
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(target=self._server.run, name="station-http", daemon=True)

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def start(self, timeout: float = 20.0) -> BackgroundServer:
        import time

        self._thread.start()
        deadline = time.monotonic() + timeout
        while not self._server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise RuntimeError(f"the station did not start on {self.url}")
            time.sleep(0.05)
        return self

    def stop(self) -> None:
        self._server.should_exit = True
        self._thread.join(timeout=10.0)
        self.station.viser_server.stop()
