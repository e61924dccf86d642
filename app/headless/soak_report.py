"""``tflex soak``'s output: progress while the day runs (rich), the figures as a table and
JSON, and the day's plot (matplotlib): apexes against the reference on the day's time
axis, the script's events and the losses, the impulse gain and COR the controller used,
and the process's memory."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from app.headless.soak import Soak, summary

PARTIAL_EVERY_S = 60.0
"""Wall seconds between writes of the day so far (``complete`` false) to the JSON: a long
day can be read while it runs."""


def _legend(ax: Any) -> None:
    if ax.get_legend_handles_labels()[0]:  # a day before its first bounce has none
        ax.legend(loc="upper right", fontsize=8, markerscale=4)


def plot_day(soak: Soak, path: Path) -> None:
    """Three panels on the day's time axis (hours): apexes (settled dark, the rest light)
    and the reference, with the events (grey) and the unplanned losses (red); the impulse
    gain and the filtered COR at each bounce; the resident memory."""
    rec = soak.rec
    fig, axes = plt.subplots(3, 1, figsize=(14, 9), sharex=True, height_ratios=(3, 1.4, 1))
    ax = axes[0]
    if rec.apexes:
        a = np.array([(t, apex, ref, ok) for t, apex, ref, ok in rec.apexes], dtype=float)
        h = a[:, 0] / 3600.0
        ok = a[:, 3] > 0
        ax.plot(h[~ok], a[~ok, 1], ".", ms=2, color="tab:blue", alpha=0.25, label="settling")
        ax.plot(h[ok], a[ok, 1], ".", ms=2, color="tab:blue", label=f"apex ({ok.sum()} settled)")
        ax.plot(h, a[:, 2], "-", lw=0.8, color="k", label="reference")
    for t, what in rec.events:
        ax.axvline(t / 3600.0, color="0.7", lw=0.5)
        ax.annotate(
            what,
            (t / 3600.0, 0.02),
            xycoords=("data", "axes fraction"),
            rotation=90,
            fontsize=6,
            color="0.4",
        )
    for i, (t, _why) in enumerate(rec.losses):
        ax.axvline(t / 3600.0, color="r", lw=1.2, label="unplanned loss" if i == 0 else None)
    ax.set_ylabel("apex (m)")
    ax.set_title(
        f"soak on {soak.plant}, seed {soak.seed}: {rec.runs} runs, {rec.bounces} bounces, "
        f"{len(rec.losses)} unplanned losses"
    )
    _legend(ax)
    ax = axes[1]
    if rec.gains:
        g = np.array(rec.gains, dtype=float)
        ax.plot(g[:, 0] / 3600.0, g[:, 1], ".", ms=1.5, label="impulse gain in use")
        ax.plot(g[:, 0] / 3600.0, g[:, 2], ".", ms=1.5, label="filtered COR")
    ax.set_ylabel("estimate")
    _legend(ax)
    ax = axes[2]
    if rec.rss:
        r = np.array(rec.rss, dtype=float)
        ax.plot(r[:, 0] / 3600.0, r[:, 1], ".-")
    ax.set_ylabel("RSS (MB)")
    ax.set_xlabel("simulated time of the day (h)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _table(out: dict[str, Any]) -> Table:
    t = Table(title="soak")
    t.add_column("figure")
    t.add_column("value")
    for k, v in out.items():
        if isinstance(v, float):
            v = f"{v:.4g}"
        elif isinstance(v, dict):
            v = ", ".join(
                f"{a}={b:.4g}" if isinstance(b, float) else f"{a}={b}" for a, b in v.items()
            )
        t.add_row(k, str(v))
    return t


def soak_command(
    hours: float,
    plant: str,
    seed: int,
    json_path: str | None = None,
    plot_path: str | None = None,
) -> dict[str, Any]:
    """Build the day (ValueError naming a bad argument, before anything runs), run it
    with a progress bar, print the figures, write the JSON and the plot (the JSON of the
    day so far every ``PARTIAL_EVERY_S`` too)."""
    for what, p in (("--json", json_path), ("--plot", plot_path)):
        if p is not None and not Path(p).resolve().parent.is_dir():
            raise ValueError(f"{what} {p}: its directory does not exist")
    soak = Soak(hours, plant, seed)
    console = Console()
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[hours]:.2f} h simulated"),
        TextColumn("{task.fields[bounces]} bounces"),
        TextColumn("{task.fields[losses]} losses"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=console) as bar:
        task = bar.add_task(f"soak {plant}", total=hours * 3600.0, hours=0.0, bounces=0, losses=0)

        written = [time.perf_counter()]

        def show(s: Soak) -> None:
            bar.update(
                task,
                completed=min(s.t, hours * 3600.0),
                hours=s.t / 3600.0,
                bounces=s.rec.bounces,
                losses=len(s.rec.losses),
            )
            if time.perf_counter() - written[0] >= PARTIAL_EVERY_S:
                s.clocks()
                # the day so far; the JSON only: plotting in this process would show
                # in the memory the soak measures
                _write(s, summary(s), json_path, None)
                written[0] = time.perf_counter()

        out = soak.run(show)
        show(soak)
    console.print(_table(out))
    _write(soak, out, json_path, plot_path)
    if plot_path is not None:
        console.print(f"plot: {plot_path}")
    return out


def _write(soak: Soak, out: dict[str, Any], json_path: str | None, plot_path: str | None) -> None:
    if json_path is not None:
        Path(json_path).write_text(json.dumps(out, indent=2) + "\n")
    if plot_path is not None:
        plot_day(soak, Path(plot_path))
