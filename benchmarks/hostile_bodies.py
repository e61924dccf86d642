"""The issue's hostile bodies, fast, against a running station: answers and log cost.

    python -m benchmarks.hostile_bodies [--requests 2000] [--json FILE]

Sends ``--requests`` requests cycling through bodies JSON cannot echo (NaN, Infinity,
1e999, lone surrogates in values and keys) to ``POST /api/login`` and, logged in, to
``PUT /api/settings``, over one keep-alive connection. Prints the answers by status, the
requests a second and the bytes the server wrote to its log, beside the floor: as many
bare ``GET /api/status`` requests. ``--json FILE`` writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import http.client
import time

from benchmarks._common import write_json
from benchmarks._station import HOST, station

LOGIN = [
    b'{"pin": NaN}',
    b'{"pin": Infinity}',
    b"[1e999]",
    b'{"pin": "\\ud800"}',
    b'{"\\ud800": 1}',
]
JSON = {"content-type": "application/json"}
SETTINGS = [
    b'{"drop_height": NaN}',
    b'{"reference_height": "\\ud800"}',
    b'{"mode": "\\udfff"}',
    b'{"x_target": 1e999}',
]


def run(port: int, n: int, token: str | None) -> tuple[dict[int, int], float]:
    c = http.client.HTTPConnection(HOST, port, timeout=10)
    codes: dict[int, int] = {}
    t0 = time.perf_counter()
    for k in range(n):
        if token is None:
            c.request("GET", "/api/status")
        elif k % 2:
            c.request(
                "POST", "/api/login", LOGIN[k % len(LOGIN)], {"content-type": "application/json"}
            )
        else:
            headers = JSON | {"authorization": f"Bearer {token}"}
            c.request("PUT", "/api/settings", SETTINGS[k % len(SETTINGS)], headers)
        r = c.getresponse()
        r.read()
        codes[r.status] = codes.get(r.status, 0) + 1
        if r.getheader("connection") == "close":
            c.close()
            c = http.client.HTTPConnection(HOST, port, timeout=10)
    c.close()
    return codes, n / (time.perf_counter() - t0)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--requests", type=int, default=2000)
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    with station() as st:
        token = st.login()
        log0 = len(st.log_text())
        codes, rate = run(st.port, args.requests, None)
        log1 = len(st.log_text())
        floor = {"answers": codes, "per_s": rate, "log_bytes": log1 - log0}
        print(
            f"floor: {args.requests} GET /api/status: {codes}, {rate:.0f}/s, log +{log1 - log0} B"
        )
        codes, rate = run(st.port, args.requests, token)
        log2 = len(st.log_text())
        fives = sum(v for k, v in codes.items() if k >= 500)
        hostile = {"answers": dict(sorted(codes.items())), "per_s": rate, "5xx": fives}
        hostile["log_bytes"] = log2 - log1
        print(
            f"{args.requests} hostile bodies: {dict(sorted(codes.items()))}, {rate:.0f}/s, "
            f"5xx: {fives} (target 0), log +{log2 - log1} B"
        )
    if args.json:
        write_json(args.json, {"requests": args.requests, "floor": floor, "hostile": hostile})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
