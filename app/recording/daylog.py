"""The day log: the booth's runs, faults, operator actions and uptime in one SQLite file.

Embedded, no server: a file in the station's data folder. It survives a restart and a
power cut: WAL journal, ``synchronous=NORMAL`` (a power cut loses at most the last
transactions, never the file), each event written in one transaction. A file that cannot
be opened as a database is moved aside (``*.corrupt-<time>``) and a new one started; a row
that cannot be read is skipped and counted, so nothing in the file stops the station.

A *run* is one bouncing: it begins when the station reaches ``bouncing`` and ends when it
leaves it; how it ended is the state it went to (``stopped``, ``lost``, ``fault``,
``estop``, or ``idle``). Its bounces are the contacts counted while it bounced; the
longest streak of a day is its run with the most bounces.
"""

from __future__ import annotations

import contextlib
import csv
import io
import sqlite3
import threading
import time
from dataclasses import asdict, dataclass
from datetime import datetime
from pathlib import Path
from typing import Any

SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    id INTEGER PRIMARY KEY, start REAL NOT NULL, end REAL, mode TEXT,
    drop_height REAL, reference_height REAL, bounces INTEGER NOT NULL DEFAULT 0,
    ended TEXT, attract INTEGER NOT NULL DEFAULT 0);
CREATE TABLE IF NOT EXISTS faults (
    id INTEGER PRIMARY KEY, t REAL NOT NULL, code TEXT NOT NULL, message TEXT,
    severity TEXT);
CREATE TABLE IF NOT EXISTS actions (
    id INTEGER PRIMARY KEY, t REAL NOT NULL, action TEXT NOT NULL, detail TEXT);
CREATE TABLE IF NOT EXISTS uptime (
    id INTEGER PRIMARY KEY, start REAL NOT NULL, last_seen REAL NOT NULL);
CREATE INDEX IF NOT EXISTS runs_start ON runs(start);
CREATE INDEX IF NOT EXISTS faults_t ON faults(t);
"""

RUN_ENDINGS = ("stopped", "lost", "fault", "estop", "idle")


@dataclass(frozen=True, slots=True)
class RunRow:
    id: int
    start: float  # Unix time, s
    end: float | None
    mode: str | None
    drop_height: float | None
    reference_height: float | None
    bounces: int
    ended: str | None  # stopped | lost | fault | estop | idle, None while it runs
    attract: bool  # the station's own demo, not an operator's run


def day_bounds(day: datetime | None = None) -> tuple[float, float]:
    """The local calendar day's [start, end) in Unix time (today's by default)."""
    d = (day or datetime.now()).replace(hour=0, minute=0, second=0, microsecond=0)
    start = d.timestamp()
    return start, start + 86400.0


class DayLog:
    """One station's day log. Methods are thread-safe (one connection, one lock)."""

    def __init__(self, path: str | Path, clock: Any = time.time) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._clock = clock
        self._lock = threading.Lock()
        self.skipped_rows = 0
        self.moved_aside: Path | None = None
        self._db = self._open()
        self._run: int | None = None
        self._uptime = self._write(
            "INSERT INTO uptime (start, last_seen) VALUES (?, ?)", (self._clock(),) * 2
        )

    def _open(self) -> sqlite3.Connection:
        try:
            return self._connect()
        except sqlite3.DatabaseError:
            aside = self.path.with_name(f"{self.path.name}.corrupt-{int(self._clock())}")
            self.path.replace(aside)
            for suffix in ("-wal", "-shm"):
                side = self.path.with_name(self.path.name + suffix)
                with contextlib.suppress(FileNotFoundError):
                    side.unlink()
            self.moved_aside = aside
            return self._connect()

    def _connect(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None)
        try:
            db.execute("PRAGMA journal_mode=WAL")
            db.execute("PRAGMA synchronous=NORMAL")
            db.executescript(SCHEMA)
            db.execute("SELECT count(*) FROM runs").fetchone()
        except sqlite3.DatabaseError:
            db.close()
            raise
        return db

    def _write(self, sql: str, args: tuple[Any, ...]) -> int:
        with self._lock:
            cur = self._db.execute("BEGIN IMMEDIATE")
            try:
                cur = self._db.execute(sql, args)
                self._db.execute("COMMIT")
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            return int(cur.lastrowid or 0)

    # ---- what the station reports -------------------------------------------------
    def run_started(self, settings: dict[str, Any], attract: bool = False) -> int:
        """A run began, with the operator's (or the demo's) settings."""
        self._run = self._write(
            "INSERT INTO runs (start, mode, drop_height, reference_height, attract)"
            " VALUES (?, ?, ?, ?, ?)",
            (
                self._clock(),
                settings.get("mode"),
                settings.get("drop_height"),
                settings.get("reference_height"),
                int(attract),
            ),
        )
        return self._run

    def bounce(self) -> None:
        """One more bounce of the current run (none running: nothing)."""
        if self._run is not None:
            self._write("UPDATE runs SET bounces = bounces + 1 WHERE id = ?", (self._run,))

    def run_ended(self, how: str) -> None:
        """The current run ended in state ``how`` (:data:`RUN_ENDINGS`)."""
        if how not in RUN_ENDINGS:
            raise ValueError(f"a run ends in one of {', '.join(RUN_ENDINGS)}, not {how!r}")
        if self._run is not None:
            self._write(
                "UPDATE runs SET end = ?, ended = ? WHERE id = ?", (self._clock(), how, self._run)
            )
            self._run = None

    def fault(self, code: str, message: str = "", severity: str = "error") -> None:
        self._write(
            "INSERT INTO faults (t, code, message, severity) VALUES (?, ?, ?, ?)",
            (self._clock(), code, message, severity),
        )

    def action(self, action: str, detail: str = "") -> None:
        """An operator's action (``login``, ``arm``, ``settings``, ...) and its detail."""
        self._write(
            "INSERT INTO actions (t, action, detail) VALUES (?, ?, ?)",
            (self._clock(), action, detail),
        )

    def alive(self) -> None:
        """The station is still up (called now and then: the uptime's last sign)."""
        self._write("UPDATE uptime SET last_seen = ? WHERE id = ?", (self._clock(), self._uptime))

    # ---- what the operator and the kiosk read ---------------------------------------
    def runs(self, since: float = 0.0, until: float = float("inf")) -> list[RunRow]:
        with self._lock:
            rows = self._db.execute(
                "SELECT id, start, end, mode, drop_height, reference_height, bounces, ended,"
                " attract FROM runs WHERE start >= ? AND start < ? ORDER BY start",
                (since, until if until != float("inf") else 1e300),
            ).fetchall()
        out = []
        for r in rows:
            try:
                out.append(RunRow(int(r[0]), float(r[1]), _opt_float(r[2]), r[3],
                                  _opt_float(r[4]), _opt_float(r[5]), int(r[6]), r[7],
                                  bool(r[8])))  # fmt: skip
            except (TypeError, ValueError):
                self.skipped_rows += 1
        return out

    def day(self, day: datetime | None = None) -> dict[str, Any]:
        """A day's summary: runs and how they ended, bounces, the longest streak, faults by
        code, logins and the station's uptime (s) that day."""
        start, end = day_bounds(day)
        runs = self.runs(start, end)
        endings = {k: sum(r.ended == k for r in runs) for k in RUN_ENDINGS}
        with self._lock:
            faults = self._db.execute(
                "SELECT code, count(*) FROM faults WHERE t >= ? AND t < ? GROUP BY code",
                (start, end),
            ).fetchall()
            logins = self._db.execute(
                "SELECT count(*) FROM actions WHERE action = 'login' AND t >= ? AND t < ?",
                (start, end),
            ).fetchone()[0]
            spans = self._db.execute(
                "SELECT start, last_seen FROM uptime WHERE last_seen >= ? AND start < ?",
                (start, end),
            ).fetchall()
        uptime = sum(max(0.0, min(b, end) - max(a, start)) for a, b in spans)
        return {
            "date": datetime.fromtimestamp(start).date().isoformat(),
            "runs": len(runs),
            "bounces": sum(r.bounces for r in runs),
            "longest_streak": max((r.bounces for r in runs), default=0),
            "ended": endings,
            "faults": {str(code): int(n) for code, n in faults},
            "logins": int(logins),
            "uptime_s": uptime,
        }

    def runs_csv(self, since: float = 0.0) -> str:
        """The runs since ``since`` as CSV, one row a run, times in ISO 8601."""
        buf = io.StringIO()
        fields = list(RunRow.__dataclass_fields__)
        w = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
        w.writeheader()
        for r in self.runs(since):
            row = asdict(r)
            for k in ("start", "end"):
                if row[k] is not None:
                    row[k] = datetime.fromtimestamp(row[k]).isoformat(timespec="seconds")
            w.writerow(row)
        return buf.getvalue()

    def close(self) -> None:
        with self._lock:
            self._db.close()


def _opt_float(x: Any) -> float | None:
    return None if x is None else float(x)
