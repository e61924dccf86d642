"""Guessing the operator PIN from many addresses: how many wrong PINs the station takes.

    python -m benchmarks.pin_budget [--seconds 65] [--addresses 39] [--threads 8] [--json FILE]

Guesses as fast as the station answers, each from one of ``--addresses`` loopback source
addresses (127.0.0.2 ...) with a new ``X-Forwarded-For`` every request, for
``--seconds``. Prints the wrong PINs the station took (401) in the worst sliding minute
(target <= 10) and the refusals (429), beside the floor: how many bare
``GET /api/status`` requests it answers in the same time, i.e. how many guesses it
could have taken. ``--json FILE`` writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import http.client
import threading
import time

from benchmarks._common import write_json
from benchmarks._station import HOST, station


def attempt(port: int, source: str, forwarded: str) -> int:
    conn = http.client.HTTPConnection(HOST, port, timeout=10, source_address=(source, 0))
    try:
        conn.request(
            "POST",
            "/api/login",
            body=b'{"pin": "000000"}',
            headers={"content-type": "application/json", "x-forwarded-for": forwarded},
        )
        return conn.getresponse().status
    finally:
        conn.close()


def status_rate(port: int, seconds: float) -> float:
    conn = http.client.HTTPConnection(HOST, port, timeout=10)
    n = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        conn.request("GET", "/api/status")
        conn.getresponse().read()
        n += 1
    conn.close()
    return n / seconds


def shortest_span(times: list[float], n: int) -> float:
    """The shortest time in which ``n`` of ``times`` fell (inf if fewer)."""
    times = sorted(times)
    spans = [b - a for a, b in zip(times, times[n - 1 :], strict=False)]
    return min(spans, default=float("inf"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=65.0)
    ap.add_argument("--addresses", type=int, default=39)
    ap.add_argument("--threads", type=int, default=8)
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    with station() as st:
        token = st.login()  # the operator, logged in before the guessing starts
        floor = status_rate(st.port, 3.0)
        wrong: list[float] = []
        codes: dict[int, int] = {}
        lock = threading.Lock()
        t_end = time.monotonic() + args.seconds

        slowest = [0.0]

        def guesser(k: int) -> None:
            i = k
            while time.monotonic() < t_end:
                source = f"127.0.0.{2 + i % args.addresses}"
                t0 = time.monotonic()
                code = attempt(st.port, source, f"198.51.100.{i % 250}")
                t1 = time.monotonic()
                with lock:
                    codes[code] = codes.get(code, 0) + 1
                    if code == 401:
                        wrong.append(t1)
                        slowest[0] = max(slowest[0], t1 - t0)
                i += args.threads

        threads = [threading.Thread(target=guesser, args=(k,)) for k in range(args.threads)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        total = sum(codes.values())
        print(
            f"floor: GET /api/status {floor:.0f} requests/s "
            f"(= {floor * 60:.0f} guesses a minute the station could answer)"
        )
        print(
            f"{args.addresses} addresses, {args.seconds:.0f} s: {total} attempts "
            f"({total / args.seconds:.0f}/s), answers {dict(sorted(codes.items()))}"
        )
        print(
            f"wrong PINs taken: {len(wrong)}; any 11 of them took at least "
            f"{shortest_span(wrong, 11):.2f} s (target: >= 60 s, i.e. <= 10 a minute; "
            f"client clock, each answer within {slowest[0] * 1e3:.0f} ms of the server's)"
        )
        session, report = st.request("/api/session", token=token)
        print(f"the operator's session during the lock: {session}, report {report}")
        code, _ = st.request("/api/login", {"pin": st.pin})
        print(f"a new login with the right PIN right after: {code}")
    if args.json:
        figures: dict[str, object] = {
            "floor_status_per_s": floor,
            "floor_guesses_per_min": floor * 60,
        }
        figures |= {"addresses": args.addresses, "seconds": args.seconds, "attempts": total}
        figures |= {"answers": dict(sorted(codes.items())), "wrong_pins": len(wrong)}
        figures |= {"span_of_11_wrong_s": shortest_span(wrong, 11)}
        figures |= {"slowest_answer_ms": slowest[0] * 1e3, "session_during_lock": session}
        write_json(args.json, figures | {"session_report": report, "login_after": code})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
