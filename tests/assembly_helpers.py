"""Shared bits of the assembly-plan checks (tests/headless/test_same_assembly_plan.py and the
checks run on flights other modules fly anyway): the targets a log commanded per phase, and
the check that a headless log flew `fieldbci.mission.assembly.assembly_plan`."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldbci.headless.runner import run_headless
from fieldbci.mission import Mission
from fieldbci.mission.assembly import AssemblyPlan
from fieldbci.telemetry import FlightLog, read_log
from fieldbci.telemetry.reader import FlightLogData

MAX_SIM_S = 35.0  # past every assembly checked (cruise starts by 31 s; the phases are checked)


def phase_window(data: FlightLogData, phase: str, after: str) -> tuple[int, int]:
    """[start, end) log times of the phase `phase`, which ends where `after` begins."""
    marks = {m["phase"]: t for m, t in zip(data.topic("/mission").messages, data.topic("/mission").t_ns, strict=True)}
    assert phase in marks and after in marks, f"log phases: {sorted(marks)}"
    return int(marks[phase]), int(marks[after])


def distinct(pos: np.ndarray) -> np.ndarray:
    keep = np.concatenate([[True], np.any(np.abs(np.diff(pos, axis=0)) > 1e-6, axis=1)])
    return pos[keep]


def planned(plan: AssemblyPlan, k: int) -> np.ndarray:
    """Transit point then slot (one point where the layer is the slot's altitude)."""
    return distinct(np.array([plan.transit_ned_m(k), plan.slot(k)]))


def targets(data: FlightLogData, k: int, window: tuple[int, int]) -> np.ndarray:
    """The distinct position setpoints vehicle k was given in `window`, in order."""
    sp = data.vehicle(k, "setpoint")
    sel = (sp.t_ns >= window[0]) & (sp.t_ns < window[1])
    pos = sp.vectors("pos_ned_m")[sel]
    return distinct(pos[np.all(np.isfinite(pos), axis=1)])


def headless_log(mission: Mission, path: Path) -> FlightLogData:
    log = FlightLog.create(path, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        # Stopped soon after the assembly: the cruise is not what is compared here.
        run_headless(mission, follower_policy="expert", seed=0, log=log, max_sim_s=MAX_SIM_S)
    finally:
        log.close()
    return read_log(path)


def check_headless_flies_plan(data: FlightLogData, plan: AssemblyPlan) -> None:
    takeoff = phase_window(data, "takeoff", "assemble")
    assemble = phase_window(data, "assemble", "cruise_start")
    for k in range(plan.n_vehicles):
        # Takeoff: straight up from its launch spot to its layer, which is the altitude SITL
        # sets as MIS_TAKEOFF_ALT for that vehicle.
        up = targets(data, k, takeoff)
        assert up.shape == (1, 3), (k, up)
        np.testing.assert_allclose(up[0, :2], plan.ground_ned_m[k, :2], atol=1e-6)
        assert -up[0, 2] == pytest.approx(plan.takeoff_alt_m(k), abs=1e-6)
        # Assembly: the transit point in the layer, then the slot; the same two SITL flies.
        seq = targets(data, k, assemble)
        want = planned(plan, k)
        assert seq.shape == want.shape, (k, seq, want)
        np.testing.assert_allclose(seq, want, atol=1e-6)
    # Every vehicle really starts where the plan's takeoff column begins.
    truth = [data.vehicle(k, "truth") for k in range(plan.n_vehicles)]
    np.testing.assert_allclose([tr.vectors("pos_ned_m")[0, :2] for tr in truth], plan.ground_ned_m[:, :2], atol=0.05)
    # And flown as planned, no pair came closer than min_separation_m before the cruise.
    n_t = min(int(np.searchsorted(tr.t_ns, assemble[1])) for tr in truth)
    pos = np.stack([tr.vectors("pos_ned_m")[:n_t] for tr in truth], axis=1)  # (T, n, 3), 50 Hz
    d = np.linalg.norm(pos[:, :, None, :] - pos[:, None, :, :], axis=-1)
    d[:, np.arange(plan.n_vehicles), np.arange(plan.n_vehicles)] = np.inf
    assert data.mission is not None
    assert d.min() >= data.mission.swarm.min_separation_m, f"closest pair {d.min():.2f} m"


def check_plan_differs_per_vehicle(mission: Mission, plan: AssemblyPlan) -> None:
    """Different missions, different plans: the comparison is not between constants."""
    assert len(set(np.round(-plan.layer_down_m, 3))) == mission.n_vehicles
