"""Smoke test of the station as the booth starts it: ``tflex serve`` on the built-in
simulator, checked from outside over HTTP and the telemetry WebSocket.

    python deploy/smoke.py [--timeout 120]

Starts ``tflex serve`` on two free loopback ports with a fresh operator PIN in its
environment, waits for ``GET /api/status``, logs in with the PIN, checks that the
session is accepted (``POST /api/logout`` answers 200) and that a wrong PIN is refused,
reads one telemetry message, then stops the server with SIGINT (Ctrl-C) and checks that
it exits cleanly. Exit status 0 when all of that holds; otherwise one line on stderr
saying which step failed, and the server's output.
"""

from __future__ import annotations

import argparse
import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any

from websockets.sync.client import connect


class SmokeError(Exception):
    """One step of the smoke test failed."""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def request(url: str, body: dict[str, Any] | None = None, token: str | None = None) -> Any:
    """One JSON request; returns the decoded answer, raises urllib's HTTPError on 4xx/5xx."""
    data = None if body is None else json.dumps(body).encode()
    headers = {"content-type": "application/json"}
    if token is not None:
        headers["authorization"] = f"Bearer {token}"
    req = urllib.request.Request(url, data=data, headers=headers)
    with urllib.request.urlopen(req, timeout=10) as resp:
        return json.loads(resp.read())


def wait_for_status(base: str, proc: subprocess.Popen[bytes], timeout: float) -> dict[str, Any]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SmokeError(f"tflex serve exited with {proc.returncode} before answering")
        try:
            status: dict[str, Any] = request(f"{base}/api/status")
            return status
        except (urllib.error.URLError, ConnectionError):
            time.sleep(0.5)
    raise SmokeError(f"GET /api/status did not answer within {timeout:.0f} s")


def check(base: str, ws_url: str, pin: str) -> list[str]:
    """The checks against a running station; returns one line a check passed."""
    done = []
    try:
        request(f"{base}/api/login", {"pin": "not-the-pin"})
        raise SmokeError("a wrong PIN was accepted")
    except urllib.error.HTTPError as exc:
        if exc.code != 401:
            raise SmokeError(f"a wrong PIN got {exc.code}, expected 401") from None
    done.append("wrong PIN refused (401)")
    token = request(f"{base}/api/login", {"pin": pin})["token"]
    request(f"{base}/api/logout", {}, token=token)
    done.append("login with the PIN from the environment, session accepted")
    with connect(ws_url, open_timeout=10) as ws:
        msg = json.loads(ws.recv(timeout=10))
    if msg.get("type") != "telemetry" or "state" not in msg:
        raise SmokeError(f"the first telemetry message is not one: {str(msg)[:200]}")
    done.append(f"telemetry message read (state {msg['state']}, seq {msg['seq']})")
    return done


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--timeout", type=float, default=120.0, help="seconds to wait for start")
    args = ap.parse_args(argv)
    # the tflex beside this interpreter (a venv run without activating it), else PATH's
    beside = Path(sys.executable).parent / "tflex"
    exe = str(beside) if beside.exists() else shutil.which("tflex")
    if exe is None:
        print("smoke: no tflex command on PATH (install the station first)", file=sys.stderr)
        return 1
    port, vport, pin = free_port(), free_port(), f"{secrets.randbelow(10**6):06d}"
    env = dict(os.environ, TFLEX_OPERATOR_PIN=pin, TFLEX_ATTRACT="false")
    cmd = [exe, "serve", "--host", "127.0.0.1", "--port", str(port), "--viser-port", str(vport)]
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    base = f"http://127.0.0.1:{port}"
    try:
        status = wait_for_status(base, proc, args.timeout)
        print(f"smoke: /api/status after {time.monotonic() - t0:.1f} s: {status['state']}")
        for line in check(base, f"ws://127.0.0.1:{port}/api/telemetry", pin):
            print(f"smoke: {line}")
    except SmokeError as exc:
        proc.kill()
        out = proc.communicate()[0].decode(errors="replace")
        print(f"smoke: FAILED: {exc}\n--- tflex serve output ---\n{out}", file=sys.stderr)
        return 1
    proc.send_signal(signal.SIGINT)
    try:
        out = proc.communicate(timeout=30)[0].decode(errors="replace")
    except subprocess.TimeoutExpired:
        proc.kill()
        print("smoke: FAILED: tflex serve did not stop within 30 s of SIGINT", file=sys.stderr)
        return 1
    if proc.returncode != 0:
        print(f"smoke: FAILED: tflex serve exited with {proc.returncode}\n{out}", file=sys.stderr)
        return 1
    print(f"smoke: stopped cleanly; passed in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
