"""``tflex report DAY.sqlite --plot FILE.png``: a booth day from its day log
(:mod:`app.recording.daylog`), read only: bounces per hour, each run's streak and how it
ended, and the faults on the day's time axis."""

from __future__ import annotations

import sqlite3
from collections import Counter
from datetime import datetime
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

ENDINGS = {"stopped": "#3d8bfd", "lost": "#ff5a3c", "fault": "#b000b0", "estop": "#000000"}


def read_day(path: Path) -> dict[str, Any]:
    """Runs and faults of a day log, without writing to it (a read-only connection)."""
    db = sqlite3.connect(f"file:{path}?mode=ro", uri=True)
    try:
        runs = db.execute(
            "SELECT start, end, bounces, ended, attract FROM runs ORDER BY start"
        ).fetchall()
        faults = db.execute("SELECT t, code FROM faults ORDER BY t").fetchall()
    except sqlite3.DatabaseError as exc:
        raise ValueError(f"{path.name} is not a day log: {exc}") from None
    finally:
        db.close()
    return {"runs": runs, "faults": faults}


def summary(day: dict[str, Any]) -> dict[str, Any]:
    runs = day["runs"]
    per_hour = Counter(datetime.fromtimestamp(r[0]).hour for r in runs for _ in range(r[2]))
    return {
        "runs": len(runs),
        "bounces": sum(r[2] for r in runs),
        "longest_streak": max((r[2] for r in runs), default=0),
        "ended": dict(Counter(r[3] or "running" for r in runs)),
        "faults": dict(Counter(code for _, code in day["faults"])),
        "bounces_per_hour": {f"{h:02d}:00": n for h, n in sorted(per_hour.items())},
    }


def plot_day(day: dict[str, Any], out: Path, title: str) -> None:
    runs, faults = day["runs"], day["faults"]
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True)
    hours = [datetime.fromtimestamp(r[0]).replace(minute=0, second=0) for r in runs]
    per_hour = Counter(h for h, r in zip(hours, runs, strict=True) for _ in range(r[2]))
    if per_hour:
        ax1.bar(list(per_hour), list(per_hour.values()), width=1 / 24 * 0.9, align="edge")
    ax1.set_ylabel("bounces per hour")
    ax1.set_title(title)
    for ended, colour in ENDINGS.items():
        pts = [(datetime.fromtimestamp(r[0]), r[2]) for r in runs if r[3] == ended]
        if pts:
            ax2.scatter(*zip(*pts, strict=True), s=18, color=colour, label=f"run ended: {ended}")
    for t, _code in faults:
        ax2.axvline(datetime.fromtimestamp(t), color="#b000b0", alpha=0.25, lw=1)
    if faults:
        ax2.plot([], [], color="#b000b0", alpha=0.5, label=f"faults ({len(faults)})")
    ax2.set_ylabel("bounces in the run (streak)")
    ax2.set_xlabel("time of day")
    ax2.legend(loc="upper left", fontsize=8)
    fig.autofmt_xdate()
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
