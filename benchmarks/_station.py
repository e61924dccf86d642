"""A station started as the booth starts it (``tflex serve`` on the lumped simulator, in a
process of its own) on free loopback ports, for the benchmarks."""

from __future__ import annotations

import contextlib
import json
import math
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


class RssSampler:
    """Resident memory of named process groups over time (``psutil``), sampled every
    ``every_s`` in a thread: ``groups`` maps a name to a function giving the pids of the
    group now (a browser is a tree of processes; a pid that went away counts 0)."""

    def __init__(self, groups: dict[str, Any], every_s: float = 5.0) -> None:
        import threading

        self.groups = groups
        self.every_s = every_s
        self.samples: dict[str, list[tuple[float, float]]] = {name: [] for name in groups}
        self.until = math.inf
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="rss-sampler", daemon=True)

    def start(self, seconds: float = math.inf) -> RssSampler:
        """Sample for ``seconds`` at most (the window: not while the clients close)."""
        self.until = time.monotonic() + seconds
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=10)

    def sample(self) -> None:
        import psutil

        now = time.monotonic()
        for name, pids in self.groups.items():
            total = 0
            for pid in pids():
                with contextlib.suppress(psutil.Error):
                    total += psutil.Process(pid).memory_info().rss
            self.samples[name].append((now, total / 2**20))

    def _run(self) -> None:
        while not self._stop.is_set() and time.monotonic() < self.until:
            self.sample()
            self._stop.wait(self.every_s)

    def slopes(self, skip_s: float = 60.0) -> dict[str, dict[str, float | int | None]]:
        """Per group: start and end RSS (MB), and the least-squares slope in MB/h over
        the samples after the first ``skip_s`` (start-up, the browser's first frames);
        None with fewer than three samples left."""
        out: dict[str, dict[str, float | int | None]] = {}
        for name, rows in self.samples.items():
            if not rows:
                out[name] = {"n": 0}
                continue
            t0 = rows[0][0]
            # a group that is gone (the browser closed at the end) counts no more
            kept = [(t, mb) for t, mb in rows if t - t0 >= skip_s and mb > 0]
            slope = None
            if len(kept) >= 3:
                t = np.array([r[0] for r in kept]) / 3600.0
                mb = np.array([r[1] for r in kept])
                slope = float(np.polyfit(t - t[0], mb, 1)[0])
            out[name] = {
                "n": len(kept),
                "start_mb": rows[0][1],
                "end_mb": kept[-1][1] if kept else rows[-1][1],
                "slope_mb_per_h": slope,
            }
        return out


def pids_where(pred: Any, root: int | None = None) -> list[int]:
    """The pids of ``root``'s descendants (all processes without one) for which
    ``pred(cmdline)`` holds."""
    import psutil

    procs = psutil.Process(root).children(recursive=True) if root else psutil.process_iter()
    out = []
    for p in procs:
        with contextlib.suppress(psutil.Error):
            if pred(" ".join(p.cmdline())):
                out.append(p.pid)
    return out
