"""Report plots (PNG), after the thesis's figures 3.9-3.11 and 4.7."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.ticker import LogLocator, NullFormatter, StrMethodFormatter

from app.headless.run import ERROR_KEYS, RunResult

_LABELS = {
    "v_in": "incoming velocity $v_b^i$",
    "v_out": "outgoing velocity $v_b^o$",
    "v_in_pred": "predicted incoming velocity $\\hat v_b^i$",
    "dt_pred": "predicted flight time $\\Delta\\hat t$",
}


_SHORT = {
    "v_in": "$v_b^i$",
    "v_out": "$v_b^o$",
    "v_in_pred": "$\\hat v_b^i$",
    "dt_pred": "$\\Delta\\hat t$",
}
TARGET_PCT = 1.0
"""The |relative error| each estimate should stay under at the 95th percentile (%)."""


def _spread_panel(ax: Any, errors: dict[str, Any], apex: Any) -> None:
    """One run's spread: every bounce's |relative error| as a dot per estimate (and the
    settled apexes'), the 95th percentile as a bar, the 1 % target as a line."""
    rows = [(_SHORT[k], np.abs(errors[k])) for k in _SHORT] + [("apex", np.abs(apex))]
    rng = np.random.default_rng(0)  # the same jitter every time
    for y, (_name, v) in enumerate(rows):
        if len(v):
            ax.plot(v, y + rng.uniform(-0.18, 0.18, len(v)), ".", ms=4, alpha=0.7)
            ax.plot([np.percentile(v, 95)] * 2, [y - 0.3, y + 0.3], "r-", lw=2)
    ax.axvline(TARGET_PCT, color="k", ls="--", lw=0.8, label="1 %")
    ax.plot([], [], "r-", lw=2, label="95th percentile")
    ax.set_yticks(range(len(rows)), [f"{n} ({len(v)})" for n, v in rows])
    ax.set_ylim(len(rows) - 0.5, -0.5)
    ax.set_xlabel("|relative error| (%)")
    ax.set_title("spread per bounce", fontsize=10)
    ax.legend(loc="upper right", fontsize=8)


def plot_run(result: RunResult, path: Path) -> None:
    """Ball and platform height over time with the apexes against the reference (fig. 3.11),
    the contact force as the station measured it, and the spread of the errors."""
    rec, s = result.record, result.summary
    if s.get("mode", "1d") != "1d":
        _plot_sideways(result, path)
        return
    fig = plt.figure(figsize=(14, 6.5))
    grid = fig.add_gridspec(2, 2, width_ratios=[2.6, 1], height_ratios=[3, 1])
    ax1 = fig.add_subplot(grid[0, 0])
    ax2 = fig.add_subplot(grid[1, 0], sharex=ax1)
    ax1.plot(rec.t, rec.ball_z, lw=0.8, label="ball (lowest point above neutral surface)")
    ax1.plot(rec.t, rec.platform_z, lw=0.8, label="platform z")
    ref = s["reference_height"]
    ax1.axhline(ref, color="k", ls="--", lw=0.8, label=f"reference {ref:.2f} m")
    ax1.axhspan(0.95 * ref, 1.05 * ref, color="g", alpha=0.1, label="±5 %")
    ax1.plot(s["apex_times"], s["apexes"], "rv", ms=4, label="apexes")
    ax1.set_ylabel("height (m)")
    ax1.set_title(_run_title(s))
    ax1.legend(loc="upper right", fontsize=8)
    ax2.plot(rec.t, rec.force_measured, lw=0.7, label="measured")
    ax2.plot(rec.t, rec.force_true, lw=0.7, ls=":", label="true")
    ax2.set_ylabel("contact force (N)")
    ax2.set_xlabel("time (s)")
    ax2.legend(loc="upper right", fontsize=8)
    _spread_panel(fig.add_subplot(grid[:, 1]), result.errors, result.apex_errors)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _run_title(s: dict[str, Any]) -> str:
    status = "tracking" if s["tracking"] else "sustained" if s["sustained"] else "NOT sustained"
    med = s["apex_rel_error_median"]
    return (
        f"{s['scenario']}: {s['bounces']} bounces, {status}; apex error median "
        + (f"{med:+.2f} %" if med is not None else "n/a")
        + f"; missed {s['missed_impacts']}, false {s['false_impacts']} impacts"
    )


def _histogram(ax: Any, v: Any, title: str, target: float | None = TARGET_PCT) -> None:
    """|relative error| of every pooled bounce: log counts (the tail stays visible), the
    50th and 95th percentiles and the target marked, what lies beyond the axis said."""
    a = np.abs(v)
    if len(a):
        p50, p95 = np.percentile(a, [50.0, 95.0])
        hi = max(float(np.percentile(a, 99.9)), 1.25 * (target or 0.0), 1.1 * float(p95))
        beyond = int(np.sum(a > hi))
        ax.hist(np.minimum(a, hi), bins=np.linspace(0.0, hi, 61), color="tab:blue")
        ax.set_yscale("log")
        ax.set_ylim(bottom=0.7)
        ax.yaxis.set_major_locator(LogLocator(base=10, subs=(1.0, 2.0, 5.0)))
        ax.yaxis.set_major_formatter(StrMethodFormatter("{x:g}"))
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.axvline(float(p50), color="g", lw=1.2, label=f"p50 {p50:.3f} %")
        ax.axvline(float(p95), color="r", lw=1.2, label=f"p95 {p95:.3f} %")
        if target is not None:
            ax.axvline(target, color="k", ls="--", lw=0.8, label=f"{target:g} % target")
        if beyond:
            ax.plot([], [], " ", label=f"{beyond} beyond {hi:.2f} % (last bin)")
        ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"{title} ({len(a)} bounces)", fontsize=10)
    ax.set_xlabel("|relative error| (%)")
    ax.set_ylabel("bounces")


def plot_sweep(result: dict[str, Any], path: Path) -> None:
    """The spread over all bounces of all cases (after figs. 3.9-3.10, as |error|): one
    histogram per estimate and one of the settled apexes, and what the figures leave out."""
    errs = result["_errors"]
    fig, axes = plt.subplots(2, 3, figsize=(15, 8))
    for ax, key in zip(axes.flat, ERROR_KEYS, strict=False):
        _histogram(ax, errs[key], _LABELS[key])
    apex = result.get("_apex_errors", np.zeros(0))
    _histogram(axes[1, 1], apex, "settled apex height", target=None)
    _counts_panel(axes[1, 2], result)
    fig.suptitle(
        f"sweep {result['sweep']}: {result['sustained']}/{result['cases']} sustained, "
        f"{result['tracking_cases']} tracking (last 5 apexes within ±5 %)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _counts_panel(ax: Any, r: dict[str, Any]) -> None:
    """The counts beside the histograms: impacts missed and false, and what was left out."""
    lines = [
        f"cases {r['cases']}, sustained {r['sustained']}, tracking {r['tracking_cases']}",
        f"apexes within ±5 % (all cases): {100 * r['apex_within_5pct']:.1f} %",
        f"impacts detected {r['detected_impacts']}",
        f"missed {r['missed_impacts']}, false {r['false_impacts']}",
        f"detected, no estimate {r['unestimated_impacts']}",
        f"begun in the last 20 ms {r['late_contacts']}",
        "estimates not scored:",
        *(f"    {k.replace('_', ' ')}: {v}" for k, v in r["unscored_estimates"].items()),
    ]
    ax.axis("off")
    ax.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=9)
    ax.set_title("counts", fontsize=10)


def _plot_sideways(result: RunResult, path: Path) -> None:
    """2D/3D: x and z against time with the references (thesis figure 4.7) and the
    landing points on the plate against the aimed-at points."""
    rec, s = result.record, result.summary
    fig = plt.figure(figsize=(14, 9))
    grid = fig.add_gridspec(3, 2, width_ratios=[2.2, 1])
    ax_z = fig.add_subplot(grid[0, 0])
    ax_x = fig.add_subplot(grid[1, 0], sharex=ax_z)
    ax_f = fig.add_subplot(grid[2, 0], sharex=ax_z)
    ax_p = fig.add_subplot(grid[:2, 1])
    _spread_panel(fig.add_subplot(grid[2, 1]), result.errors, result.apex_errors)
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
    fig.suptitle(f"{_run_title(s)}; {s.get('intermediate_bounces')} intermediate bounces")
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
