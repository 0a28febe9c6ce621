"""Headless and SITL fly the same takeoff and assembly: the targets the headless runner
commands (read back from its MCAP log) are, per vehicle, the targets of the plan that the
SITL controllers fly (`fieldbci.mission.assembly.assembly_plan`, handed to every
`flight.assemble`): layer altitude (the takeoff altitude SITL sets), transit point, slot.
On tiny.yaml the SITL side is also flown for real and its log compared the same way."""

from __future__ import annotations

import asyncio
import math
from pathlib import Path

import numpy as np
import pytest

from fieldbci.api import generate_missions
from fieldbci.controllers.flight import ARRIVE_TOL_M
from fieldbci.headless.runner import run_headless
from fieldbci.mission import Mission, load_mission
from fieldbci.mission.assembly import AssemblyPlan, assembly_plan
from fieldbci.telemetry import FlightLog, read_log
from fieldbci.telemetry.reader import FlightLogData
from fieldbci.trial.trial import Trial

REPO = Path(__file__).resolve().parents[2]
FAMILIES = REPO / "missions" / "families"


def _missions() -> list[Mission]:
    shipped = [load_mission(REPO / "missions" / f"{n}.yaml") for n in ("tiny", "spiral_5", "spiral_8")]
    # Seeds never used elsewhere: missions nobody tuned the plan on.
    drawn = (generate_missions(FAMILIES / "spiral_5.yaml", 1, 1313)
             + generate_missions(FAMILIES / "spiral_8.yaml", 1, 1314))
    return shipped + drawn


MISSIONS = _missions()
MAX_SIM_S = 35.0  # past every assembly here (cruise starts by 31 s; the phases are checked)


def _phase_window(data: FlightLogData, phase: str, after: str) -> tuple[int, int]:
    """[start, end) log times of the phase `phase`, which ends where `after` begins."""
    marks = {m["phase"]: t for m, t in zip(data.topic("/mission").messages, data.topic("/mission").t_ns, strict=True)}
    assert phase in marks and after in marks, f"log phases: {sorted(marks)}"
    return int(marks[phase]), int(marks[after])


def _distinct(pos: np.ndarray) -> np.ndarray:
    keep = np.concatenate([[True], np.any(np.abs(np.diff(pos, axis=0)) > 1e-6, axis=1)])
    return pos[keep]


def _planned(plan: AssemblyPlan, k: int) -> np.ndarray:
    """Transit point then slot (one point where the layer is the slot's altitude)."""
    return _distinct(np.array([plan.transit_ned_m(k), plan.slot(k)]))


def _targets(data: FlightLogData, k: int, window: tuple[int, int]) -> np.ndarray:
    """The distinct position setpoints vehicle k was given in `window`, in order."""
    sp = data.vehicle(k, "setpoint")
    sel = (sp.t_ns >= window[0]) & (sp.t_ns < window[1])
    pos = sp.vectors("pos_ned_m")[sel]
    return _distinct(pos[np.all(np.isfinite(pos), axis=1)])


def _headless_log(mission: Mission, path: Path) -> FlightLogData:
    log = FlightLog.create(path, mission=mission, seed=0, speed=0.0, source="sim")
    try:
        # Stopped soon after the assembly: the cruise is not what is compared here.
        run_headless(mission, follower_policy="expert", seed=0, log=log, max_sim_s=MAX_SIM_S)
    finally:
        log.close()
    return read_log(path)


def _check_headless_flies_plan(data: FlightLogData, plan: AssemblyPlan) -> None:
    takeoff = _phase_window(data, "takeoff", "assemble")
    assemble = _phase_window(data, "assemble", "cruise_start")
    for k in range(plan.n_vehicles):
        # Takeoff: straight up from its launch spot to its layer, which is the altitude SITL
        # sets as MIS_TAKEOFF_ALT for that vehicle.
        up = _targets(data, k, takeoff)
        assert up.shape == (1, 3), (k, up)
        np.testing.assert_allclose(up[0, :2], plan.ground_ned_m[k, :2], atol=1e-6)
        assert -up[0, 2] == pytest.approx(plan.takeoff_alt_m(k), abs=1e-6)
        # Assembly: the transit point in the layer, then the slot; the same two SITL flies.
        seq = _targets(data, k, assemble)
        want = _planned(plan, k)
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


@pytest.mark.parametrize("mission", MISSIONS, ids=[m.name for m in MISSIONS])
def test_headless_takeoff_and_assembly_targets_are_the_sitl_plan(mission: Mission, tmp_path: Path) -> None:
    data = _headless_log(mission, tmp_path / "headless.mcap")
    plan = assembly_plan(mission)
    _check_headless_flies_plan(data, plan)
    # Different missions, different plans: the comparison is not between constants.
    assert len(set(np.round(-plan.layer_down_m, 3))) == mission.n_vehicles


def test_tiny_headless_and_sitl_logs_command_the_same_assembly(tmp_path: Path) -> None:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    plan = assembly_plan(mission)
    head = _headless_log(mission, tmp_path / "headless.mcap")

    async def fly() -> None:
        async with Trial(mission, policy="expert", speed=math.inf, seed=0, log_path=tmp_path / "sitl.mcap",
                         base_port=0, score=False) as trial:
            await trial.run()

    asyncio.run(fly())
    sitl = read_log(tmp_path / "sitl.mcap")
    h_win = _phase_window(head, "assemble", "cruise_start")
    s_win = _phase_window(sitl, "assemble", "cruise_start")
    events = sitl.topic("/events").messages
    for k in range(mission.n_vehicles):
        # The takeoff altitude each SITL controller asked its vehicle for.
        asked = [e["message"] for e in events if e.get("vehicle") == k and e["kind"] == "takeoff"]
        assert asked == [f"takeoff to {plan.takeoff_alt_m(k):.1f} m"], asked
        h, s = _targets(head, k, h_win), _targets(sitl, k, s_win)
        assert h.shape == s.shape == _planned(plan, k).shape, (k, h, s)
        np.testing.assert_allclose(h, s, atol=1e-4)  # MCAP floats: the same numbers both ways
    # And the SITL vehicles climbed to those layers: when the assembly begins each one is
    # at its layer, to the arrival tolerance the controllers wait for.
    for k in range(mission.n_vehicles):
        tr = sitl.vehicle(k, "truth")
        alt = -tr.vectors("pos_ned_m")[tr.t_ns < s_win[0], 2]
        assert alt[-1] == pytest.approx(plan.takeoff_alt_m(k), abs=ARRIVE_TOL_M + 1.0), k  # truth: plus the nav error
