"""A 20 MB request body against the station: refused with 413, and what it costs the
server's memory.

    python -m benchmarks.body_limit [--mb 20] [--json FILE]

Sends a login body of ``--mb`` MB twice over raw loopback sockets: once with its
Content-Length (refused from the headers), once chunked without one (refused once the
bytes read pass the limit). Prints the status and the server's RSS growth for each,
beside the floor: the RSS growth over 500 bare ``GET /api/status`` requests.
``--json FILE`` writes the figures as JSON too.
"""

from __future__ import annotations

import argparse
import socket

from benchmarks._common import write_json
from benchmarks._station import HOST, RunningStation, station

HEAD = b"POST /api/login HTTP/1.1\r\nhost: station\r\ncontent-type: application/json\r\n"


def send_body(st: RunningStation, mb: int, chunked: bool) -> tuple[str, int]:
    """Send the body as far as the server takes it; the status line and bytes sent."""
    total = mb * 1024 * 1024
    block = b"1" * 65536
    sent = 0
    with socket.create_connection((HOST, st.port), timeout=30) as s:
        if chunked:
            s.sendall(HEAD + b"transfer-encoding: chunked\r\n\r\n")
        else:
            s.sendall(HEAD + f"content-length: {total}\r\n\r\n".encode())
        try:
            while sent < total:
                if chunked:
                    s.sendall(f"{len(block):x}\r\n".encode() + block + b"\r\n")
                else:
                    s.sendall(block)
                sent += len(block)
        except OSError:
            pass  # the server answered and closed the connection
        answer = b""
        try:
            while chunk := s.recv(65536):
                answer += chunk
        except OSError:
            pass
    return answer.split(b"\r\n", 1)[0].decode(errors="replace"), sent


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mb", type=int, default=20)
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    figures: dict[str, object] = {"mb": args.mb}
    with station() as st:
        for _ in range(50):  # warm up: the first requests allocate caches
            st.request("/api/status")
        r0 = st.rss_mb()
        for _ in range(500):
            st.request("/api/status")
        floor = st.rss_mb() - r0
        figures |= {"floor_rss_mb": r0, "floor_rss_growth_mb": floor}
        print(f"floor: 500 GET /api/status: RSS {r0:.1f} MB, growth {floor:+.2f} MB")
        for chunked in (False, True):
            before = st.rss_mb()
            status, sent = send_body(st, args.mb, chunked)
            grown = st.rss_mb() - before
            how = "chunked, no length" if chunked else "with Content-Length"
            key = "chunked" if chunked else "content_length"
            figures[key] = {"status": status, "sent_mb": sent / 2**20, "rss_growth_mb": grown}
            print(
                f"{args.mb} MB body {how}: {status!r} after {sent / 2**20:.1f} MB sent; "
                f"RSS growth {grown:+.2f} MB (target < 10 MB; floor {floor:+.2f} MB)"
            )
    if args.json:
        write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
