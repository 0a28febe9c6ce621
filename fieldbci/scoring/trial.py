"""Score one flight log from the log alone (the mission comes from its metadata)."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fieldbci.mission.slots import slot_positions_ned
from fieldbci.scoring import metrics as mt
from fieldbci.scoring.complete import completeness
from fieldbci.scoring.faults import fault_report, faulted_vehicles
from fieldbci.telemetry.reader import FlightLogData, FlightLogError, read_log

log = logging.getLogger(__name__)
NS = mt.NS


@dataclass
class TrialSeries:
    """Time series behind the scores, for plots: truth aligned on the master's ticks."""

    t_ns: NDArray[np.int64]  # (T,)
    pos_ned_m: NDArray[np.float64]  # (T, V, 3), NaN where a vehicle has no sample
    slot_ned_m: NDArray[np.float64]  # (T, N, 3) theoretical slots
    error_m: NDArray[np.float64]  # (T, N)
    separation: mt.Separation
    phases: list[tuple[int, str, int | None]]
    mission_times: mt.MissionTimes
    radio_t_ns: NDArray[np.int64]
    radio_delivered: NDArray[np.bool_]
    radio_receiver: NDArray[np.int64]
    # Per transmission, for the radio figure: SINR (dB), delay (s, NaN when lost), distance (m).
    radio_sinr_db: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    radio_delay_s: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    radio_distance_m: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


def _r(x: float | None, nd: int = 6) -> float | None:
    if x is None or not np.isfinite(x):
        return None
    return round(float(x), nd)


def _truth(data: FlightLogData) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """Truth of every vehicle on the master's ticks: t (T,), pos (T,V,3), yaw of master (T,), airborne (T,V)."""
    n_v = data.n_vehicles
    master = data.vehicle(0, "truth")
    order = np.argsort(master.t_ns, kind="stable")
    t = master.t_ns[order]
    pos = np.full((len(t), n_v, 3), np.nan)
    airborne = np.zeros((len(t), n_v), dtype=bool)
    yaw = master.vectors("rpy_rad")[order, 2] if len(t) else np.zeros(0)  # only the master's heading is needed
    for k in range(n_v):
        tr = data.vehicle(k, "truth")
        o = np.argsort(tr.t_ns, kind="stable")
        idx, ok = mt.match_times(t, tr.t_ns[o])
        if not ok.any():
            continue
        p = tr.vectors("pos_ned_m")[o]
        ground = tr.scalars("on_ground", fill=0.0)[o] > 0.5
        pos[ok, k] = p[idx[ok]]
        airborne[ok, k] = ~ground[idx[ok]]
    return t, pos, yaw, airborne


truth_on_master_ticks = _truth  # public name, for tables that need `airborne` beside the scores


def _energy(comp_j: float, comm_j: float, prop_j: float) -> dict[str, float | None]:
    """The energy figures of DESIGN "Metrics": `comp_comm` is the paper's (computation plus
    communication), `total` adds propulsion, by far the largest part."""
    return {
        "computation": _r(comp_j, 12),
        "communication": _r(comm_j, 12),
        "comp_comm": _r(comp_j + comm_j, 12),
        "propulsion": _r(prop_j, 3),
        "total": _r(comp_j + comm_j + prop_j, 9),
    }


def _correct_actions(data: FlightLogData, truth_t_ns: NDArray[np.int64], truth_yaw_rad: NDArray[np.float64],
                     offsets_frd_m: NDArray[np.float64]) -> NDArray[np.float64]:
    """(S, N, 3) the rigid-slot correct action of every follower at each master setpoint,
    in the order the setpoints were logged (`mt.rigid_slot_velocity_ned_mps`).

    The commanded yaw rate is the setpoint's `yaw_rate_radps` where logged; logs from before
    that field derive it from the commanded headings (`mt.commanded_yaw_rate_radps`). The
    slot offset turns with the master's true heading at the setpoint (as the slots of the
    position error do), its commanded heading where the truth has no sample near."""
    sp = data.vehicle(0, "setpoint")
    n = len(sp)
    if n == 0:
        return np.zeros((0, len(offsets_frd_m), 3))
    order = np.argsort(sp.t_ns, kind="stable")
    t_ns = sp.t_ns[order]
    vel = sp.vectors("vel_ned_mps", fill=0.0)[order]
    yaw_cmd = sp.scalars("yaw_rad")[order]
    rate = sp.scalars("yaw_rate_radps")[order]
    missing = ~np.isfinite(rate)
    if missing.any():
        rate[missing] = mt.commanded_yaw_rate_radps(t_ns, yaw_cmd)[missing]
    idx, ok = mt.match_times(t_ns, truth_t_ns, tol_ns=100_000_000)
    heading = np.where(ok, truth_yaw_rad[idx] if len(truth_t_ns) else 0.0, yaw_cmd)
    unknown = ~np.isfinite(heading)
    heading[unknown] = 0.0
    rate[unknown] = 0.0  # no heading at all: nothing to turn the slot by
    correct = np.empty((n, len(offsets_frd_m), 3))
    correct[order] = mt.rigid_slot_velocity_ned_mps(vel, rate, heading, offsets_frd_m)
    return correct


def _check_vehicles(data: FlightLogData) -> None:
    missing = [k for k in range(data.n_vehicles) if len(data.vehicle(k, "truth")) == 0]
    if missing and len(missing) == data.n_vehicles:
        raise FlightLogError(f"{data.path}: no ground truth (/uav*/truth) in the log: nothing to score")
    if missing:
        names = ", ".join(f"uav{k}" for k in missing)
        raise FlightLogError(
            f"{data.path}: vehicle(s) {names} missing: the mission flies {data.n_vehicles} vehicles "
            f"but the log has no /uav{{k}}/truth for {names}"
        )


def score_data(data: FlightLogData, *, with_series: bool = False) -> tuple[dict[str, Any], TrialSeries | None]:
    """Scores of a read log as a JSON-ready dict (and the series behind them)."""
    mission = data.mission
    if mission is None:
        raise FlightLogError(f"{data.path}: no mission in the log's metadata")
    _check_vehicles(data)
    n_v, n_f = mission.n_vehicles, mission.n_followers
    warnings: list[str] = []
    if data.truncated:
        warnings.append(f"log truncated ({data.truncation_reason}): scored up to the last complete chunk")

    # --- mission phases and windows --------------------------------------------------------
    mtopic = data.topic("/mission")
    phases = [str(x) for x in mtopic.column("phase")] if len(mtopic) else []
    hidx = [m.get("hover_index") for m in mtopic.messages] if len(mtopic) else []
    times = mt.mission_times(mtopic.t_ns, phases, hidx, len(mission.path.hover_points))
    t, pos, yaw, airborne = _truth(data)
    t_last = int(t[-1]) if len(t) else 0
    if times.cruise_start_ns is None:
        warnings.append("no cruise_start on /mission: mission-window metrics are null")
    if times.end_ns is None:
        warnings.append("the log ends before the mission did: completion_time_s is null")
    done = completeness(data, times, t_last)
    w0 = times.cruise_start_ns
    # The mission window ends at the mission's end; a run cut short ends where it was cut
    # (abort, dead vehicles, landing), never at whatever the log happens to hold after.
    w1 = done.cutoff_ns if done.cutoff_ns is not None else t_last
    window = [(w0, w1)] if w0 is not None and w1 > w0 else []
    hover_holes = [(a, min(b, w1) if b is not None else w1) for a, b in times.hovers if a < w1]
    cruise_end = min(times.cruise_end_ns, w1) if times.cruise_end_ns is not None else w1
    cruise_legs = mt.subtract_intervals((w0, cruise_end), hover_holes) if window and w0 is not None else []

    # --- relative position error -----------------------------------------------------------
    offsets = mission.slot_offsets_frd_m()
    slots = slot_positions_ned(pos[:, 0], yaw, offsets) if len(t) else np.zeros((0, n_f, 3))
    err = np.linalg.norm(pos[:, 1:] - slots, axis=-1)  # (T, N), NaN where missing
    in_win = mt.in_intervals(t, window)
    in_cru = mt.in_intervals(t, cruise_legs)

    def mean_err(mask: NDArray[np.bool_], col: int | None = None) -> float | None:
        e = err[mask] if col is None else err[mask, col]
        e = e[np.isfinite(e)]
        return float(e.mean()) if e.size else None

    # --- normalized reward on setpoints ----------------------------------------------------
    def commands(k: int) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
        sp = data.vehicle(k, "setpoint")
        # A setpoint without a velocity (position mode) holds position: zero velocity command.
        return sp.t_ns, sp.vectors("vel_ned_mps", fill=0.0) if len(sp) else np.zeros((0, 3))

    mt_ns, mv = commands(0)
    reward: float | None = None
    reward_mcmd: float | None = None
    reward_per: list[float | None] = [None] * n_f
    reward_mcmd_per: list[float | None] = [None] * n_f
    if window:
        fcmds = [commands(k) for k in range(1, n_v)]
        kw: dict[str, Any] = {"tolerance_mps": mission.scoring.action_tolerance_mps,
                              "delay_s": mission.scoring.action_delay_s, "t0_ns": w0, "t1_ns": w1}
        correct = _correct_actions(data, t, yaw, offsets)
        reward, reward_per = mt.normalized_reward(mt_ns, correct, fcmds, **kw)
        reward_mcmd, reward_mcmd_per = mt.normalized_reward(mt_ns, mv, fcmds, **kw)
    if w0 is not None and len(mt_ns) == 0:
        warnings.append("no master setpoints: normalized_reward is null")

    # --- energy ------------------------------------------------------------------------------
    cpu_hz = mission.cpu_hz()
    xi = mission.compute.xi
    e_comp = [mt.computation_energy_j(data.vehicle(k, "policy").scalars("compute_cycles", fill=0.0), float(cpu_hz[k]), xi)
              if len(data.vehicle(k, "policy")) else 0.0 for k in range(n_v)]
    radio = data.topic("/radio")
    if len(radio):
        sender = radio.scalars("sender").astype(np.int64)
        receiver = radio.scalars("receiver").astype(np.int64)
        delivered = radio.scalars("delivered", fill=0.0) > 0.5
        sinr_db = radio.scalars("sinr_db")
        bits = radio.scalars("bits")
        delay = radio.scalars("delay_s")
        e_tx = mt.communication_energy_j(sinr_db, delivered, bits, mission.radio)
        logged = radio.scalars("energy_j")
        if not np.allclose(e_tx, logged, rtol=1e-6, atol=1e-15):
            warnings.append("communication energy recomputed from SINR (eqs. 6-9) differs from the logged energy_j")
    else:
        sender = receiver = np.zeros(0, dtype=np.int64)
        delivered = np.zeros(0, dtype=bool)
        delay = e_tx = np.zeros(0)
    e_comm = [float(e_tx[sender == k].sum()) for k in range(n_v)]
    e_prop = []
    for k in range(n_v):
        tr = data.vehicle(k, "truth")
        o = np.argsort(tr.t_ns, kind="stable")
        e_prop.append(mt.propulsion_energy_j(tr.t_ns[o], tr.scalars("propulsion_power_w", fill=0.0)[o]))

    # --- separation and link -----------------------------------------------------------------
    sep = mt.separation(t, pos, airborne, mission.swarm.min_separation_m)

    def link(mask: NDArray[np.bool_]) -> dict[str, Any]:
        n = int(mask.sum())
        dl = delay[mask & delivered]
        return {
            "transmissions": n,
            "delivered": int((mask & delivered).sum()),
            "delivery_ratio": _r(float((mask & delivered).sum()) / n) if n else None,
            "delay_s": _r(float(dl.mean()), 9) if dl.size else None,
            "delay_p95_s": _r(float(np.percentile(dl, 95)), 9) if dl.size else None,
            "delay_max_s": _r(float(dl.max()), 9) if dl.size else None,
        }

    all_link = link(np.ones(len(delivered), dtype=bool))

    # --- assemble ----------------------------------------------------------------------------
    info = data.info
    hit = faulted_vehicles(mission)
    per_vehicle = []
    for k in range(n_v):
        row: dict[str, Any] = {
            "vehicle": k,
            "role": "master" if k == 0 else "follower",
            "slot": None if k == 0 else mission.swarm.slots[k - 1],
            "cpu_hz": float(cpu_hz[k]),
            "energy_j": _energy(e_comp[k], e_comm[k], e_prop[k]),
            "min_separation_m": _r(sep.per_vehicle_min_m[k]),
            "samples": len(data.vehicle(k, "truth")),
            "failed": k in done.failed,  # left the trial (lost, failsafe, controller failure)
            "faults": hit.get(k, []),  # indices of the mission's faults that hit this vehicle
        }
        if k > 0:
            row["normalized_reward"] = _r(reward_per[k - 1])
            row["normalized_reward_master_cmd"] = _r(reward_mcmd_per[k - 1])
            row["mean_position_error_m"] = _r(mean_err(in_win, k - 1))
            row["mean_position_error_cruise_m"] = _r(mean_err(in_cru, k - 1))
            row["max_position_error_m"] = _r(float(np.nanmax(err[in_win, k - 1]))) if in_win.any() else None
            row["link"] = link(receiver == k)
        per_vehicle.append(row)

    ec, em, ep = sum(e_comp), sum(e_comm), sum(e_prop)
    scores: dict[str, Any] = {
        "log": str(data.path),
        "mission": mission.name,
        "mission_sha256": info.get("mission_sha256", mission.sha256),
        "policy_algo": info.get("policy_algo", ""),
        "policy_sha256": info.get("policy_sha256", ""),
        "source": info.get("source", ""),
        "seed": int(info["seed"]) if info.get("seed", "").lstrip("-").isdigit() else None,
        "n_followers": n_f,
        "truncated": data.truncated,
        "complete": done.complete,
        "incomplete_reasons": done.reasons,
        "completed": times.end_ns is not None,
        "duration_s": _r((t_last - int(t[0])) / NS if len(t) else 0.0, 3),
        "normalized_reward": _r(reward),
        "normalized_reward_master_cmd": _r(reward_mcmd),
        "mean_position_error_m": _r(mean_err(in_win)),
        "mean_position_error_cruise_m": _r(mean_err(in_cru)),
        "completion_time_s": _r(times.completion_time_s, 3),
        "energy_j": _energy(ec, em, ep),
        "energy_per_vehicle_j": _r((ec + em) / n_v, 12),
        "min_separation_m": _r(sep.min_m),
        "min_separation_pair": list(sep.min_pair) if sep.min_pair else None,
        "min_separation_t_s": _r(sep.min_t_ns / NS, 3) if sep.min_t_ns is not None else None,
        "separation_violations": sep.violations,
        "separation_violation_s": _r(sep.violation_s, 3),
        "link_delivery_ratio": all_link["delivery_ratio"],
        "link_delay_s": all_link["delay_s"],
        "link": all_link,
        "window_s": {
            "mission": _r((w1 - w0) / NS, 3) if window and w0 is not None else None,
            "cruise_legs": _r(sum(b - a for a, b in cruise_legs) / NS, 3) if cruise_legs else None,
        },
        "phases_s": {
            "cruise_start": _r(w0 / NS, 3) if w0 is not None else None,
            "cruise_end": _r(times.cruise_end_ns / NS, 3) if times.cruise_end_ns is not None else None,
            "end": _r(times.end_ns / NS, 3) if times.end_ns is not None else None,
            "hovers": [[_r(a / NS, 3), _r(b / NS, 3) if b is not None else None] for a, b in times.hovers],
        },
        "per_vehicle": per_vehicle,
        "warnings": warnings,
    }
    if mission.spec.faults:  # what followed each scripted fault (scoring/faults.py); absent without faults
        scores["faults"] = fault_report(data, mission, t, pos, airborne, done.failed)
    if not done.complete:
        hide_partial(scores, done.whole_window, done.failed)
    series = None
    if with_series:
        series = TrialSeries(
            t_ns=t, pos_ned_m=pos, slot_ned_m=slots, error_m=err, separation=sep,
            phases=list(zip((int(x) for x in mtopic.t_ns), phases, hidx, strict=True)),
            mission_times=times, radio_t_ns=radio.t_ns, radio_delivered=delivered, radio_receiver=receiver,
            radio_sinr_db=radio.scalars("sinr_db") if len(radio) else np.zeros(0),
            radio_delay_s=np.where(delivered, delay, np.nan) if len(radio) else np.zeros(0),
            radio_distance_m=radio.scalars("distance_m") if len(radio) else np.zeros(0),
        )
    return scores, series


# Metrics over the mission's window: for a run that did not finish they describe only the
# part flown, so they move under "flown" and the headline fields are null.
MISSION_WINDOW_KEYS = ("normalized_reward", "normalized_reward_master_cmd", "mean_position_error_m",
                       "mean_position_error_cruise_m", "completion_time_s")
VEHICLE_WINDOW_KEYS = ("normalized_reward", "normalized_reward_master_cmd", "mean_position_error_m",
                       "mean_position_error_cruise_m", "max_position_error_m")


def hide_partial(scores: dict[str, Any], whole_window: bool, failed: set[int]) -> None:
    """Move the mission-window metrics of an incomplete run under "flown" (with its window).

    The swarm's figures always move. A follower's own figures stay where its window exists
    whole: the mission ran to its end (`whole_window`) and that follower did not fail."""
    scores["flown"] = {"window_s": dict(scores["window_s"]),
                       **{key: scores[key] for key in MISSION_WINDOW_KEYS}}
    for key in MISSION_WINDOW_KEYS:
        scores[key] = None
    for row in scores["per_vehicle"]:
        keys = [key for key in VEHICLE_WINDOW_KEYS if key in row]
        if whole_window and row["vehicle"] not in failed:
            continue
        if keys:
            row["flown"] = {key: row[key] for key in keys}
            for key in keys:
                row[key] = None


def score_log(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Scores of one flight log (JSON-ready dict; keys as in `fieldbci score --json`)."""
    scores, _ = score_data(read_log(path))
    return scores
