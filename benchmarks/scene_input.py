"""Hostile messages on the 3D scene's websocket: what they cost the station's log, and
whether any opens a share tunnel.

    python -m benchmarks.scene_input [--clients 3] [--messages 318] [--json FILE]

Each of ``--clients`` connections sends ``--messages`` malformed messages (not
msgpack, unknown types, fields of the wrong kind) and one ``ShareUrlRequest``. Prints
the server's log lines and tracebacks they caused and the station's counts
(``/api/info``), beside the floor: the log lines of the same connections sending
nothing but well-formed camera updates. ``--json FILE`` writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import time

import msgspec
import viser
from websockets.sync.client import connect

from benchmarks._common import write_json
from benchmarks._station import HOST, RunningStation, station

enc = msgspec.msgpack.encode
CAMERA = {
    "type": "ViewerCameraMessage",
    "wxyz": (1.0, 0.0, 0.0, 0.0),
    "position": (1.0, 1.0, 1.0),
    "fov": 1.0,
    "near": 0.01,
    "far": 100.0,
    "look_at": (0.0, 0.0, 0.0),
    "up_direction": (0.0, 0.0, 1.0),
    "image_height": 720,
    "image_width": 1280,
}
MALFORMED = [
    b"\x00 not msgpack",
    enc({"type": "NoSuchMessage"}),
    enc({"no": "type"}),
    enc([1, 2]),
    enc(CAMERA | {"position": None}),
    enc(CAMERA | {"fov": "wide"}),
    enc(CAMERA | {"wxyz": (1.0, 0.0)}),
    enc(CAMERA | {"near": float("nan")}),
    b"",
]
"""Messages the scene's guard drops (``tests/test_scene_guard.py`` sends them too): not
msgpack, unknown types, fields of the wrong kind, empty."""


def send_all(st: RunningStation, clients: int, messages: list[bytes]) -> None:
    for _ in range(clients):
        with connect(
            f"ws://{HOST}:{st.viser_port}",
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            max_size=None,
        ) as ws:
            for m in messages:
                ws.send(m)
            ws.ping().wait(10)  # the server has read them all
    time.sleep(0.5)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clients", type=int, default=3)
    ap.add_argument("--messages", type=int, default=318)
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    with station() as st:
        start = len(st.log_text().splitlines())
        send_all(st, args.clients, [enc(CAMERA)] * args.messages)
        floor = len(st.log_text().splitlines()) - start
        before = len(st.log_text().splitlines())
        bad = [MALFORMED[i % len(MALFORMED)] for i in range(args.messages)] + [
            enc({"type": "ShareUrlRequest"})
        ]
        send_all(st, args.clients, bad)
        lines = st.log_text().splitlines()[before:]
        tracebacks = sum("Traceback" in line for line in lines)
        share = sum("share" in line.lower() and "refused" not in line for line in lines)
        _, info = st.request("/api/info")
        print(f"floor: {args.clients} clients x {args.messages} camera updates: {floor} log lines")
        print(
            f"{args.clients} clients x ({args.messages} malformed + 1 ShareUrlRequest): "
            f"{len(lines)} log lines ({len(lines) / args.clients:.0f} a client), "
            f"{tracebacks} tracebacks, {share} share-tunnel lines; "
            f"station counts {info['scene_input']}"
        )
        for line in lines[:4]:
            print(f"  log: {line[:160]}")
    if args.json:
        figures = {"clients": args.clients, "messages": args.messages, "floor_log_lines": floor}
        figures |= {"log_lines": len(lines), "tracebacks": tracebacks, "share_lines": share}
        write_json(args.json, figures | {"station_counts": info["scene_input"]})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
