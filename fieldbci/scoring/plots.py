"""Headless PNG plots (matplotlib Agg): one trial's flight, and metrics across many trials."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from fieldbci.core.units import NS_PER_S
from fieldbci.mission.loader import Mission  # noqa: E402
from fieldbci.scoring.trial import TrialSeries  # noqa: E402

NS = NS_PER_S


LABELLED_PHASES = ("takeoff", "assemble", "cruise_start", "cruise_end", "land", "landed")


def vehicle_colour(k: int) -> Any:
    """The colour of vehicle k (0 = master) in every figure of a trial."""
    if k == 0:
        return "black"
    return matplotlib.colormaps["tab10"]((k - 1) % 10)


def trial_title(scores: dict[str, Any]) -> str:
    """mission / policy / seed, and what a reader must know before trusting the figure."""
    title = f"{scores['mission']} / {scores['policy_algo'] or '-'} / seed {scores['seed']}"
    if scores.get("truncated"):
        title += " [TRUNCATED LOG: scored up to its last complete chunk]"
    if not scores.get("completed"):
        title += " [INCOMPLETE: the mission did not finish]"
    return title


def label_rows(xs: Any, span: float, min_gap_frac: float = 0.07) -> list[int]:
    """A row for each label at x (in order given) so that labels in one row are at least
    `min_gap_frac` of the axis span apart: stacked rows never overprint."""
    gap = max(span, 1e-9) * min_gap_frac
    last: list[float] = []
    rows = []
    for x in xs:
        for r, prev in enumerate(last):
            if x - prev >= gap:
                last[r] = x
                rows.append(r)
                break
        else:
            last.append(x)
            rows.append(len(last) - 1)
    return rows


def flight_ylim(series: TrialSeries) -> tuple[float, float]:
    """(top of the slot-error axis, largest error above it): scaled to the flight proper
    (cruise start to the start of landing), not to the metres of error on the pad."""
    err = series.error_m
    if err.size == 0 or not np.isfinite(err).any():
        return 1.0, 0.0
    mt = series.mission_times
    t0 = mt.cruise_start_ns if mt.cruise_start_ns is not None else int(series.t_ns[0])
    lands = [t for t, ph, _ in series.phases if ph == "land"]
    t1 = lands[0] if lands else int(series.t_ns[-1])
    mask = (series.t_ns >= t0) & (series.t_ns <= t1)
    flight = err[mask][np.isfinite(err[mask])]
    top = max(0.5, 1.25 * float(flight.max())) if flight.size else float(np.nanmax(err))
    worst = float(np.nanmax(err))
    return top, worst if worst > top else 0.0


def _shade_phases(ax: Any, series: TrialSeries, t0_ns: int) -> None:
    mt = series.mission_times
    for i, (a, b) in enumerate(mt.hovers):
        end = b if b is not None else int(series.t_ns[-1])
        ax.axvspan((a - t0_ns) / NS, (end - t0_ns) / NS, color="tab:orange", alpha=0.15, label="hover" if i == 0 else None)
    marks = [((t - t0_ns) / NS, ph) for t, ph, _ in series.phases if ph in LABELLED_PHASES]
    lo, hi = ax.get_xlim()
    trans = ax.get_xaxis_transform()  # x in data, y in axes fraction
    for (x, ph), row in zip(marks, label_rows([x for x, _ in marks], hi - lo), strict=True):
        ax.axvline(x, color="grey", lw=0.8, ls="--")
        right = x > lo + 0.85 * (hi - lo)  # near the right edge: write leftwards, inside the axes
        ax.text(x, 0.98 - 0.08 * row, (ph + " ") if right else (" " + ph), transform=trans, va="top",
                ha="right" if right else "left", fontsize=7, color="dimgrey", clip_on=True)


def plot_trial(series: TrialSeries, mission: Mission, scores: dict[str, Any], out_dir: Path) -> list[Path]:
    """trajectories_3d.png, position_error.png, separation.png, radio.png in `out_dir`."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    t0 = int(series.t_ns[0]) if len(series.t_ns) else 0
    t_s = (series.t_ns - t0) / NS
    title = trial_title(scores)

    # 3D trajectories in ENU (z up) with the planned path and the slots every 10 s.
    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    s = np.linspace(0.0, mission.spiral.length_m, 400)
    path = mission.spiral.position_ned(s)
    ax.plot(path[:, 1], path[:, 0], -path[:, 2], color="grey", ls="--", lw=1, label="planned path")
    for k in range(series.pos_ned_m.shape[1]):
        p = series.pos_ned_m[:, k]
        ax.plot(p[:, 1], p[:, 0], -p[:, 2], lw=1.5 if k == 0 else 0.8, color=vehicle_colour(k),
                label="master" if k == 0 else f"uav{k}")
    if len(t_s):
        every = max(1, int(np.searchsorted(t_s, 10.0)))
        sl = series.slot_ned_m[::every].reshape(-1, 3)
        ax.scatter(sl[:, 1], sl[:, 0], -sl[:, 2], s=6, color="tab:green", alpha=0.5, label="slots (every 10 s)")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("up (m)")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7, loc="upper left")
    paths.append(out_dir / "trajectories_3d.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    # Whole flight above, scaled to the flight (the pad's metres of error are off scale and
    # said so); below, the mission window alone, where the errors are centimetres.
    fig, (ax, zoom) = plt.subplots(2, 1, figsize=(10, 7))
    mt = series.mission_times
    w0 = mt.cruise_start_ns if mt.cruise_start_ns is not None else t0
    w1 = mt.end_ns if mt.end_ns is not None else (int(series.t_ns[-1]) if len(series.t_ns) else t0)
    inside = (series.t_ns >= w0) & (series.t_ns <= w1)
    for a, mask in ((ax, np.ones(len(t_s), dtype=bool)), (zoom, inside)):
        for i in range(series.error_m.shape[1]):
            a.plot(t_s[mask], series.error_m[mask, i], lw=0.8, color=vehicle_colour(i + 1),
                   label=f"uav{i + 1} ({mission.swarm.slots[i]})")
        a.set_ylim(bottom=0)
        a.set_ylabel("distance to slot (m)")
    top, worst = flight_ylim(series)
    ax.set_ylim(0, top)
    lands = [t for t, ph, _ in series.phases if ph == "land"]
    if len(t_s):
        ax.axvspan(0.0, (w0 - t0) / NS, color="lightgrey", alpha=0.4, label="takeoff and assembly")
        if lands:
            ax.axvspan((lands[0] - t0) / NS, float(t_s[-1]), color="lightgrey", alpha=0.4)
    if worst > 0:
        ax.text(0.01, 0.02, f"off scale: up to {worst:.1f} m on the ground and in transit (grey)",
                transform=ax.transAxes, fontsize=7, color="dimgrey")
    if inside.any():
        zoom.set_xlim((w0 - t0) / NS, (w1 - t0) / NS)
    for a in (ax, zoom):
        _shade_phases(a, series, t0)
    zoom.set_xlabel("sim time (s)")
    ax.set_title(f"position error: {title}", fontsize=9)
    zoom.set_title("mission window (cruise_start to the end of the last hover)", fontsize=9)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))  # outside: never over the data
    paths.append(out_dir / "position_error.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 4))
    sep = series.separation.series_min_m
    ax.plot(t_s, np.where(np.isfinite(sep), sep, np.nan), lw=0.8, color="tab:blue", label="min pairwise distance")
    lim = mission.swarm.min_separation_m
    ax.axhline(lim, color="red", lw=1, label=f"min separation {lim:g} m")
    ax.set_ylim(bottom=0)
    _shade_phases(ax, series, t0)
    ax.set_xlabel("sim time (s)")
    ax.set_ylabel("m")
    ax.set_title(f"separation: {title}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    paths.append(out_dir / "separation.png")
    fig.savefig(paths[-1], dpi=110, bbox_inches="tight")
    plt.close(fig)

    paths.append(_plot_radio(series, mission, title, t0, out_dir))
    return paths


def _plot_radio(series: TrialSeries, mission: Mission, title: str, t0: int, out_dir: Path) -> Path:
    """Delivery (1 s bins), delay, distance and SINR of every broadcast, per receiver."""
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    deliv, delay, dist, sinr = axes
    if len(series.radio_t_ns):
        rt = (series.radio_t_ns - t0) / NS
        bins = np.arange(0.0, max(float(rt.max()), 1.0) + 1.0, 1.0)
        for k in np.unique(series.radio_receiver):
            m = series.radio_receiver == k
            c = vehicle_colour(int(k))
            sent, _ = np.histogram(rt[m], bins)
            ok, _ = np.histogram(rt[m & series.radio_delivered], bins)
            deliv.plot(bins[:-1] + 0.5, np.where(sent > 0, ok / np.maximum(sent, 1), np.nan), lw=0.8, color=c,
                       label=f"to uav{k}")
            if len(series.radio_delay_s):
                delay.plot(rt[m], series.radio_delay_s[m] * 1e3, ".", ms=1.5, color=c)
            if len(series.radio_distance_m):
                dist.plot(rt[m], series.radio_distance_m[m], lw=0.8, color=c)
            if len(series.radio_sinr_db):
                sinr.plot(rt[m], series.radio_sinr_db[m], ".", ms=1.0, color=c, alpha=0.6)
    sinr.axhline(mission.radio.sinr_threshold_db, color="red", lw=1,
                 label=f"outage threshold {mission.radio.sinr_threshold_db:g} dB")
    deliv.set_ylim(-0.02, 1.02)
    deliv.set_ylabel("delivered (1 s bins)")
    delay.set_ylabel("delay of delivered (ms)")
    dist.set_ylabel("distance (m)")
    dist.set_ylim(bottom=0)
    sinr.set_ylabel("SINR (dB)")
    sinr.set_xlabel("sim time (s)")
    for a in axes:
        a.grid(alpha=0.3)
        _shade_phases(a, series, t0)
    deliv.set_title(f"radio: {title}", fontsize=9)
    deliv.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    sinr.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    path = out_dir / "radio.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


PAPER_METRICS: tuple[tuple[str, str], ...] = (
    ("normalized_reward", "normalized reward"),
    ("mean_position_error_cruise_m", "relative position error (m)"),
    ("completion_time_s", "completion time (s)"),
    ("energy_j.comp_comm", "energy, comp. + comm. (J)"),
)


def plot_comparison(agg: dict[str, Any], out_dir: Path) -> Path:
    """Paper-style bars (Figs. 3-6): each metric by algorithm, grouped by swarm size, 95% CI."""
    out_dir.mkdir(parents=True, exist_ok=True)
    groups = agg["groups"]
    algos = sorted({g["policy_algo"] for g in groups})
    sizes = sorted({g["n_followers"] for g in groups})
    fig, axes = plt.subplots(1, len(PAPER_METRICS), figsize=(4.2 * len(PAPER_METRICS), 4))
    width = 0.8 / max(len(algos), 1)
    for ax, (key, label) in zip(axes, PAPER_METRICS, strict=True):
        for a, algo in enumerate(algos):
            means, errs = [], []
            for n in sizes:
                g = next((g for g in groups if g["policy_algo"] == algo and g["n_followers"] == n), None)
                m = g["metrics"].get(key) if g else None
                means.append(np.nan if not m or m["mean"] is None else m["mean"])
                errs.append(0.0 if not m or m["ci95"] is None else m["ci95"])
            x = np.arange(len(sizes)) + (a - (len(algos) - 1) / 2) * width
            ax.bar(x, means, width, yerr=errs, capsize=3, label=algo or "-")
        ax.set_xticks(np.arange(len(sizes)), [f"{n} followers" for n in sizes])
        ax.set_title(label, fontsize=10)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{agg['n_runs']} runs, mean with 95% CI")
    path = out_dir / "metrics_by_algorithm.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
