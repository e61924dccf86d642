"""A station started as the booth starts it (``tflex serve`` on the lumped simulator, in a
process of its own) on free loopback ports, for the benchmarks."""

from __future__ import annotations

import contextlib
import json
import os
import resource
import secrets
import signal
import socket
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

HOST = "127.0.0.1"


def free_port() -> int:
    with socket.socket() as s:
        s.bind((HOST, 0))
        return int(s.getsockname()[1])


@dataclass
class RunningStation:
    url: str
    port: int
    viser_port: int
    pid: int
    pin: str
    log: Any = None
    """The server's stdout and stderr, a file."""

    def log_text(self) -> str:
        self.log.flush()
        self.log.seek(0)
        return str(self.log.read().decode(errors="replace"))

    def rss_mb(self) -> float:
        """The server process's resident memory."""
        with open(f"/proc/{self.pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024
        raise RuntimeError("no VmRSS")

    def cpu_s(self) -> float:
        """CPU seconds the server process has used (user and system)."""
        with open(f"/proc/{self.pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def request(
        self, path: str, body: dict[str, Any] | None = None, token: str | None = None
    ) -> tuple[int, Any]:
        data = None if body is None else json.dumps(body).encode()
        headers = {"content-type": "application/json"}
        if token:
            headers["authorization"] = f"Bearer {token}"
        req = urllib.request.Request(self.url + path, data=data, headers=headers)
        try:
            with urllib.request.urlopen(req, timeout=30) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as exc:
            return exc.code, json.loads(exc.read() or b"null")

    def login(self) -> str:
        code, out = self.request("/api/login", {"pin": self.pin})
        if code != 200:
            raise RuntimeError(f"login: {code} {out}")
        return str(out["token"])


@contextlib.contextmanager
def station(nofile: int | None = None, **env: str) -> Iterator[RunningStation]:
    """``tflex serve --plant lumped`` with ``TFLEX_*`` overrides from ``env`` (and, with
    ``nofile``, that file-descriptor limit, soft and hard); stopped with SIGINT."""
    port, vport = free_port(), free_port()
    pin = f"{secrets.randbelow(10**6):06d}"
    environ = dict(os.environ, TFLEX_OPERATOR_PIN=pin, TFLEX_REALTIME="false")
    environ.setdefault("TFLEX_ATTRACT", "false")
    environ.update({f"TFLEX_{k.upper()}": v for k, v in env.items()})
    cmd = [
        sys.executable, "-c", "import sys; from app.cli import main; sys.exit(main())",
        "serve", "--plant", "lumped", "--host", HOST, "--port", str(port),
        "--viser-port", str(vport),
    ]  # fmt: skip
    # the server's output to a file: a pipe nobody reads would fill and block the server
    with tempfile.TemporaryFile() as log:

        def limit() -> None:
            if nofile is not None:  # at most this machine's hard limit
                n = min(nofile, resource.getrlimit(resource.RLIMIT_NOFILE)[1])
                resource.setrlimit(resource.RLIMIT_NOFILE, (n, n))

        proc = subprocess.Popen(
            cmd, env=environ, stdout=log, stderr=subprocess.STDOUT, preexec_fn=limit
        )
        st = RunningStation(f"http://{HOST}:{port}", port, vport, proc.pid, pin, log)
        try:
            _wait_for(st, proc, log)
            yield st
        finally:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _wait_for(st: RunningStation, proc: subprocess.Popen[bytes], log: Any) -> None:
    deadline = time.monotonic() + 120
    while True:
        if proc.poll() is not None:
            log.seek(0)
            err = log.read().decode(errors="replace")
            raise RuntimeError(f"tflex serve exited: {err[-2000:]}")
        try:
            st.request("/api/status")
            return
        except (urllib.error.URLError, ConnectionError):
            if time.monotonic() > deadline:
                raise RuntimeError("the station did not answer within 120 s") from None
            time.sleep(0.3)


def pct(xs: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(xs), q)) if xs else float("nan")


def summary(xs: list[float]) -> str:
    if not xs:
        return "n 0"
    return f"n {len(xs)}, p50 {pct(xs, 50):.1f}, p99 {pct(xs, 99):.1f}, max {max(xs):.1f} ms"
