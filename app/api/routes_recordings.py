"""The flight recorder's files for the operator: the black-box files of the day, and a
replay of one opened with one touch (a replay station of its own, on its own ports, which
the operator's page then shows)."""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import threading
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from fastapi import APIRouter, HTTPException, Request, status
from pydantic import BaseModel, Field

from app.api.deps import StationDep
from app.api.routes_auth import Operator

router = APIRouter(prefix="/api", tags=["recordings"])

NO_RECORDING = "this station does not record: set its recording folder (TFLEX_RECORD_DIR)"
START_S = 60.0
"""How long a replay station may take to listen."""


class ReplayIn(BaseModel):
    name: str = Field(min_length=1, max_length=120, pattern=r"^blackbox-[\w.-]+\.mcap$")


def _folder(station: Any) -> Path:
    folder: Path | None = station.settings.record_dir
    if folder is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, NO_RECORDING)
    return folder


def black_boxes(folder: Path) -> list[dict[str, Any]]:
    """The black-box files, newest first: name, reason, time, size."""
    out = []
    for p in sorted(folder.glob("blackbox-*.mcap"), reverse=True):
        parts = p.stem.split("-", 3)  # blackbox, date, time, reason
        when = None
        with contextlib.suppress(ValueError, IndexError):
            when = datetime.strptime(f"{parts[1]}-{parts[2]}", "%Y%m%d-%H%M%S").isoformat()
        reason = parts[3] if len(parts) > 3 else ""
        out.append({"name": p.name, "reason": reason, "time": when, "bytes": p.stat().st_size})
    return out


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("", 0))
        port: int = s.getsockname()[1]
        return port


class ReplayProcess:
    """At most one replay station at a time, started by the operator."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.proc: subprocess.Popen[bytes] | None = None
        self.port = 0

    def open(self, path: Path) -> int:
        with self._lock:
            self.close()
            port, vport = _free_port(), _free_port()
            # paused at its start: the page shows the whole file, however long the start took
            cmd = [sys.executable, "-m", "app", "replay", str(path), "--paused"]
            self.proc = subprocess.Popen(
                [*cmd, "--port", str(port), "--viser-port", str(vport)],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            self.port = port
            deadline = time.monotonic() + START_S
            while time.monotonic() < deadline and self.proc.poll() is None:
                with socket.socket() as s:
                    if s.connect_ex(("127.0.0.1", port)) == 0:
                        return port
                time.sleep(0.1)
            self.close()
            raise HTTPException(status.HTTP_503_SERVICE_UNAVAILABLE, "the replay did not start")

    def close(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc = None


def replays(request: Request) -> ReplayProcess:
    """The app's one replay process (``create_app`` makes it)."""
    rp: ReplayProcess = request.app.state.replay_process
    return rp


@router.get("/recordings")
def recordings(station: StationDep) -> list[dict[str, Any]]:
    """The black-box files (a lost ball, a fault, an e-stop), newest first."""
    return black_boxes(_folder(station))


@router.post("/replays")
def open_replay(
    body: ReplayIn, request: Request, _: Operator, station: StationDep
) -> dict[str, Any]:
    """Replay a black-box file: a replay station starts on its own port, paused at the
    file's start; its kiosk and operator pages are at the returned addresses (the operator
    page opens them, and resumes the replay)."""
    path = _folder(station) / body.name
    if not path.is_file():
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no black-box file {body.name}")
    port = replays(request).open(path)
    host = request.url.hostname or "127.0.0.1"
    scheme = "http"  # the replay station serves plain HTTP on the booth's network
    return {
        "name": body.name,
        "kiosk": f"{scheme}://{host}:{port}/kiosk",
        "operator": f"{scheme}://{host}:{port}/operator",
    }
