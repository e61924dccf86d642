"""Report plots (PNG), after the thesis's figures 3.9-3.11 and 4.7."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from app.headless.run import RunResult  # noqa: E402

_LABELS = {
    "v_in": "incoming velocity $v_b^i$",
    "v_out": "outgoing velocity $v_b^o$",
    "v_in_pred": "predicted incoming velocity $\\hat v_b^i$",
    "dt_pred": "predicted flight time $\\Delta\\hat t$",
}


def plot_run(result: RunResult, path: Path) -> None:
    """Ball and platform height over time with the apexes against the reference (fig. 3.11),
    and the contact force as the station measured it."""
    rec, s = result.record, result.summary
    fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(11, 6.5), sharex=True, height_ratios=[3, 1])
    ax1.plot(rec.t, rec.ball_z, lw=0.8, label="ball (lowest point above neutral surface)")
    ax1.plot(rec.t, rec.platform_z, lw=0.8, label="platform z")
    ref = s["reference_height"]
    ax1.axhline(ref, color="k", ls="--", lw=0.8, label=f"reference {ref:.2f} m")
    ax1.axhspan(0.95 * ref, 1.05 * ref, color="g", alpha=0.1, label="±5 %")
    ax1.plot(s["apex_times"], s["apexes"], "rv", ms=4, label="apexes")
    ax1.set_ylabel("height (m)")
    status = "sustained" if s["sustained"] else "NOT sustained"
    med = s["apex_rel_error_median"]
    ax1.set_title(
        f"{s['scenario']}: {s['bounces']} bounces, {status}; apex error median "
        + (f"{med:+.2f} %" if med is not None else "n/a")
    )
    ax1.legend(loc="upper right", fontsize=8)
    ax2.plot(rec.t, rec.force_measured, lw=0.7, label="measured")
    ax2.plot(rec.t, rec.force_true, lw=0.7, ls=":", label="true")
    ax2.set_ylabel("contact force (N)")
    ax2.set_xlabel("time (s)")
    ax2.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_sweep(result: dict[str, Any], path: Path) -> None:
    """Histograms of the relative estimation errors over all bounces (figs. 3.9-3.10)."""
    errs = result["_errors"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7))
    for ax, key in zip(axes.flat, ("v_in", "v_out", "v_in_pred", "dt_pred"), strict=True):
        v = errs[key]
        if len(v):
            lo, hi = np.percentile(v, [0.5, 99.5])
            ax.hist(np.clip(v, lo, hi), bins=80)
            ax.axvline(float(np.median(v)), color="r", lw=1, label=f"median {np.median(v):+.3f} %")
            ax.legend(fontsize=8)
        ax.set_title(f"{_LABELS[key]} ({len(v)} bounces)", fontsize=10)
        ax.set_xlabel("relative error (%)")
    fig.suptitle(
        f"sweep {result['sweep']}: {result['sustained']}/{result['cases']} sustained, "
        f"last 5 apexes within ±5 %: {100 * result['apex_within_5pct']:.1f} %"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
