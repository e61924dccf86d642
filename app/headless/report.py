"""Report plots (PNG), after the thesis's figures 3.9-3.11 and 4.7."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from app.headless.run import RunResult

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
    if s.get("mode", "1d") != "1d":
        _plot_sideways(result, path)
        return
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


def _plot_sideways(result: RunResult, path: Path) -> None:
    """2D/3D: x and z against time with the references (thesis figure 4.7) and the
    landing points on the plate against the aimed-at points."""
    rec, s = result.record, result.summary
    fig = plt.figure(figsize=(13, 7))
    grid = fig.add_gridspec(3, 2, width_ratios=[2.2, 1])
    ax_z = fig.add_subplot(grid[0, 0])
    ax_x = fig.add_subplot(grid[1, 0], sharex=ax_z)
    ax_f = fig.add_subplot(grid[2, 0], sharex=ax_z)
    ax_p = fig.add_subplot(grid[:, 1])
    ref = s["reference_height"]
    ax_z.plot(rec.t, rec.ball_z, lw=0.8, label="ball z")
    ax_z.axhline(ref, color="k", ls="--", lw=0.8, label=f"reference {ref:.2f} m")
    ax_z.axhspan(0.95 * ref, 1.05 * ref, color="g", alpha=0.1)
    ax_z.plot(s["apex_times"], s["apexes"], "rv", ms=4)
    ax_z.set_ylabel("height (m)")
    ax_z.legend(loc="upper right", fontsize=8)
    ax_x.plot(rec.t, 1e3 * rec.ball_x, lw=0.8, label="ball x")
    ax_x.plot(rec.t, 1e3 * rec.platform_x, lw=0.8, label="platform x")
    est_t = [e.t_o for e in rec.estimates]
    ax_x.step(
        est_t,
        [1e3 * e.target[0] for e in rec.estimates],
        where="post",
        color="k",
        ls="--",
        lw=0.8,
        label="aimed landing x",
    )
    ax_x.set_ylabel("x (mm)")
    ax_x.legend(loc="upper right", fontsize=8)
    ax_f.plot(rec.t, rec.force_measured, lw=0.7, label="measured")
    ax_f.plot(rec.t, rec.force_true, lw=0.7, ls=":", label="true")
    ax_f.set_ylabel("force (N)")
    ax_f.set_xlabel("time (s)")
    ax_f.legend(loc="upper right", fontsize=8)
    pts = np.asarray(s.get("landings", [])).reshape(-1, 2)
    aims = {tuple(np.round(e.target, 4)) for e in rec.estimates}
    if len(pts):
        ax_p.scatter(1e3 * pts[:, 0], 1e3 * pts[:, 1], s=14, label="landings")
    ax_p.scatter(
        [1e3 * a[0] for a in aims],
        [1e3 * a[1] for a in aims],
        marker="x",
        s=60,
        color="r",
        label="aimed points",
    )
    span = 1e3 * max([0.03, *np.abs(pts).ravel(), *(abs(v) for a in aims for v in a)]) + 15
    ax_p.set_xlim(-span, span)
    ax_p.set_ylim(-span, span)
    ax_p.set_aspect("equal")
    ax_p.grid(alpha=0.3)
    ax_p.set_xlabel("x (mm)")
    ax_p.set_ylabel("y (mm)")
    ax_p.legend(fontsize=8)
    med = s.get("landing_error_median_mm")
    ax_p.set_title("landing error median " + (f"{med:.1f} mm" if med is not None else "n/a"))
    status = "sustained" if s["sustained"] else "NOT sustained"
    fig.suptitle(
        f"{s['scenario']} ({s.get('mode')}): {s['bounces']} bounces, {status}, "
        f"{s.get('intermediate_bounces')} intermediate"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_compare(results: dict[str, dict[str, Any]], path: Path) -> None:
    """The same sweep under two or more settings side by side: sustained cases, apexes
    within 5 %, landing errors and intermediate bounces per case."""
    labels = list(results)
    fig, axes = plt.subplots(1, 3, figsize=(14, 4.5))
    x = np.arange(len(labels))
    sus = [results[k]["sustained"] / results[k]["cases"] for k in labels]
    within = [results[k]["apex_within_5pct"] for k in labels]
    axes[0].bar(x - 0.2, sus, 0.4, label="sustained")
    axes[0].bar(x + 0.2, within, 0.4, label="last 5 apexes within ±5 %")
    axes[0].set_xticks(x, labels)
    axes[0].set_ylim(0, 1.05)
    axes[0].set_title("fraction of cases")
    axes[0].legend(fontsize=8)
    for k in labels:
        land = [
            r["summary"].get("landing_error_median_mm")
            for _, r in results[k]["_cases"]
            if r["summary"].get("landing_error_median_mm") is not None
        ]
        inter = [r["summary"].get("intermediate_bounces", 0) for _, r in results[k]["_cases"]]
        if land:
            axes[1].hist(np.clip(land, 0, 100), bins=40, range=(0, 100), alpha=0.6, label=k)
        axes[2].hist(inter, bins=np.arange(0, max([*inter, 1]) + 2) - 0.5, alpha=0.6, label=k)
    axes[1].set_title("landing error median per case (mm)")
    axes[1].axvline(5.0, color="k", ls="--", lw=0.8)
    axes[1].legend(fontsize=8)
    axes[2].set_title("intermediate bounces per case")
    axes[2].legend(fontsize=8)
    name = next(iter(results.values()))["sweep"]
    fig.suptitle(f"sweep {name}: " + " vs ".join(labels))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
