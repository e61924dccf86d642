"""Telemetry latency with many WebSocket clients, slow readers among them.

    python -m benchmarks.telemetry_clients [--clients 30] [--slow 5] [--seconds 20]

The station (lumped simulator, attract mode keeping the ball bouncing) serves
``--clients`` telemetry clients: the kiosk (from 127.0.0.1, a process of its own, as
the kiosk's browser is) and the others from 127.0.0.3, spread over ``--procs``
processes at niceness ``--crowd-nice`` (19: they stand for other machines, whose CPU is
not the booth PC's; 0 to let them compete); ``--slow`` of them read one message every
0.5 s. Every client acknowledges
each message once it has read it, as the station's pages do (``--no-ack``: none does).
A message's latency is its arrival time minus the loop's publish time of the state it
carries (``wall_time``). Prints p50 / p99 / max for the kiosk, the other prompt clients
and the slow ones (the age of what they read), and the server's CPU, beside the floor:
the kiosk alone, measured in the same run. ``--json FILE`` writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import multiprocessing as mp
import os
import socket
import time
from typing import Any

from benchmarks._common import latency, write_json
from benchmarks._station import HOST, station, summary

SLOW_READ_S = 0.5


async def client(
    url: str,
    source: str,
    seconds: float,
    slow: bool,
    out: list[float],
    ack: bool,
    server: list[float] | None = None,
) -> None:
    from websockets.asyncio.client import connect

    host, port = url.split("//")[1].split(":")
    sock = socket.socket()
    sock.bind((source, 0))
    sock.connect((host, int(port)))
    query = "?ack=1" if ack else ""
    async with connect(f"ws://{host}:{port}/api/telemetry{query}", sock=sock, max_size=None) as ws:
        t_end = time.monotonic() + seconds
        first = True
        while time.monotonic() < t_end:
            if slow:
                await asyncio.sleep(SLOW_READ_S)
            msg = json.loads(await ws.recv())
            now = time.time()
            if ack and "n" in msg:  # as the station's pages do once a message is handled
                await ws.send(str(msg["n"]))
            if first:  # the first message repeats recent history
                first = False
                continue
            out.append((now - msg["wall_time"]) * 1e3)
            if server is not None:  # state published to frame built, in the server
                server.append((msg["sent_time"] - msg["wall_time"]) * 1e3)


def run_clients(
    url: str, source: str, n: int, slow: int, seconds: float, ack: bool, nice: int, q: Any
) -> None:
    os.nice(nice)

    async def clients() -> dict[str, list[float]]:
        prompt: list[float] = []
        slows: list[float] = []
        server: list[float] = []
        await asyncio.gather(
            *(
                client(url, source, seconds, i < slow, slows if i < slow else prompt, ack, server)
                for i in range(n)
            )
        )
        return {"prompt": prompt, "slow": slows, "server": server}

    q.put((source, asyncio.run(clients())))


def measure(
    url: str, others: int, slow: int, seconds: float, procs: int, ack: bool, nice: int
) -> dict[str, list[float]]:
    """The kiosk in a process of its own; ``others`` clients spread over ``procs``
    processes at niceness ``nice``, ``slow`` of them slow."""
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    jobs = [ctx.Process(target=run_clients, args=(url, HOST, 1, 0, seconds, ack, 0, q))]
    for k in range(procs if others else 0):
        n = others // procs + (k < others % procs)
        s = slow // procs + (k < slow % procs)
        args = (url, "127.0.0.3", n, s, seconds, ack, nice, q)
        jobs.append(ctx.Process(target=run_clients, args=args))
    for job in jobs:
        job.start()
    results = [q.get(timeout=seconds + 60) for _ in jobs]
    for job in jobs:
        job.join()
    out: dict[str, list[float]] = {"kiosk": [], "prompt": [], "slow": [], "server": []}
    for source, r in results:
        if source == HOST:
            out["kiosk"] += r["prompt"]
            out["server"] += r["server"]
        else:
            out["prompt"] += r["prompt"]
            out["slow"] += r["slow"]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=30)
    ap.add_argument("--slow", type=int, default=5)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--procs", type=int, default=3, help="processes for the other clients")
    ap.add_argument("--no-ack", action="store_true", help="clients acknowledge nothing")
    ap.add_argument(
        "--crowd-nice",
        type=int,
        default=19,
        help="niceness of the other clients' processes (they stand for other machines)",
    )
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    ack = not args.no_ack
    with station(attract="true", attract_idle_s="0.5") as st:
        time.sleep(2.0)  # the ball bouncing
        cpu0 = st.cpu_s()
        floor = measure(st.url, 0, 0, args.seconds, args.procs, ack, args.crowd_nice)
        cpu1 = st.cpu_s()
        print(
            f"floor: the kiosk alone: {summary(floor['kiosk'])} "
            f"(in the server {summary(floor['server'])}); "
            f"server CPU {100 * (cpu1 - cpu0) / args.seconds:.0f} % of a core"
        )
        res = measure(
            st.url, args.clients - 1, args.slow, args.seconds, args.procs, ack, args.crowd_nice
        )
        cpu2 = st.cpu_s()
        print(
            f"{args.clients} clients ({args.slow} slow readers, acknowledging: {ack}): "
            f"server CPU {100 * (cpu2 - cpu1) / args.seconds:.0f} % of a core"
        )
        print(f"  kiosk (target p99 <= 50 ms): {summary(res['kiosk'])}")
        print(f"    of which in the server (state to frame built): {summary(res['server'])}")
        print(f"  {args.clients - 1 - args.slow} other prompt clients: {summary(res['prompt'])}")
        print(f"  {args.slow} slow readers, age of what they read: {summary(res['slow'])}")
        every = res["kiosk"] + res["prompt"]
        print(f"  all prompt clients (target p99 <= 100 ms): {summary(every)}")
    if args.json:
        cpu = {
            "floor": 100 * (cpu1 - cpu0) / args.seconds,
            "run": 100 * (cpu2 - cpu1) / args.seconds,
        }
        figures: dict[str, object] = {"clients": args.clients, "slow": args.slow, "ack": ack}
        figures |= {"server_cpu_percent": cpu, "floor_kiosk": latency(floor["kiosk"])}
        figures["floor_kiosk_in_server"] = latency(floor["server"])
        figures |= {key: latency(res[key]) for key in ("kiosk", "server", "prompt", "slow")}
        write_json(args.json, figures | {"all_prompt": latency(every)})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
