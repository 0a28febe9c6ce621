"""`faults:` in the mission YAML: good scripts load typed, every bad one names its field, exit 2."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from fieldbci.cli import main
from fieldbci.mission import MissionError, load_mission, parse_mission
from fieldbci.mission.faults import BatteryDrop, GpsLoss, MotorFailure, WindGust

REPO = Path(__file__).resolve().parents[2]
BASE = (REPO / "missions" / "tiny.yaml").read_text()  # 3 followers, 2 hover points


def _with_faults(*faults: object) -> str:
    data = yaml.safe_load(BASE)
    data["faults"] = list(faults)
    return yaml.safe_dump(data)


def test_a_fault_script_loads_into_typed_faults() -> None:
    m = parse_mission(_with_faults(
        {"kind": "gps_loss", "vehicle": 2, "at_s": 30.0, "duration_s": 10.0},
        {"kind": "motor_failure", "vehicle": 3, "at_hover": 1, "motor": 2},
        {"kind": "battery_drop", "vehicle": "followers", "at_s": 5, "remaining": 0.12},
        {"kind": "wind_gust", "at_s": 20, "duration_s": 4, "vector_ned_mps": [0, 6, 0]},
    ))
    gps, motor, bat, wind = m.spec.faults
    assert isinstance(gps, GpsLoss) and gps.vehicles(m.n_vehicles) == (2,)
    assert (gps.at_s, gps.duration_s) == (30.0, 10.0)
    assert isinstance(motor, MotorFailure) and (motor.motor, motor.thrust_fraction, motor.at_hover) == (2, 0.0, 1)
    assert motor.duration_s is None  # absent: until the end
    assert isinstance(bat, BatteryDrop) and bat.vehicles(m.n_vehicles) == (1, 2, 3)
    assert isinstance(wind, WindGust) and wind.vehicles(m.n_vehicles) == (0, 1, 2, 3)


def test_no_faults_keeps_the_mission_hash() -> None:
    """A checkpoint or log made before `faults:` existed still matches its mission."""
    plain = parse_mission(BASE)
    assert parse_mission(_with_faults()).sha256 == plain.sha256
    # The hash main had before faults existed (tiny.yaml as shipped).
    assert plain.sha256 == "f23a07347aebda635a6537272c45c22473236a10238510d2edbe59d2677d0c1d"
    faulted = parse_mission(_with_faults({"kind": "gps_loss", "vehicle": 1, "at_s": 3.0}))
    assert faulted.sha256 != plain.sha256


GPS = {"kind": "gps_loss", "vehicle": 1, "at_s": 3.0}
BAD: list[tuple[str, object, str]] = [
    ("unknown_kind", {**GPS, "kind": "gps_lost"}, "faults.0.kind: unknown kind 'gps_lost'"),
    ("no_kind", {"vehicle": 1, "at_s": 3.0}, "faults.0.kind: required field is missing"),
    ("missing_vehicle", {**GPS, "vehicle": 4}, "faults.0.vehicle: no vehicle 4"),
    ("negative_vehicle", {**GPS, "vehicle": -1}, "faults.0.vehicle: must be a vehicle index"),
    ("vehicle_name", {**GPS, "vehicle": "leader"}, "faults.0.vehicle: must be a vehicle index"),
    ("no_vehicle", {"kind": "gps_loss", "at_s": 3.0}, "faults.0.vehicle: required field is missing"),
    ("negative_time", {**GPS, "at_s": -2.0}, "faults.0.at_s: must be >= 0"),
    ("no_start", {"kind": "gps_loss", "vehicle": 1}, "faults.0.at_s: give exactly one start"),
    ("two_starts", {**GPS, "at_hover": 0}, "faults.0.at_s: give exactly one start"),
    ("missing_hover", {"kind": "gps_loss", "vehicle": 1, "at_hover": 2}, "faults.0.at_hover: no hover point 2"),
    ("zero_duration", {**GPS, "duration_s": 0}, "faults.0.duration_s: must be > 0"),
    ("motor_number", {"kind": "motor_failure", "vehicle": 1, "at_s": 1, "motor": 5}, "faults.0.motor: must be <= 4"),
    ("thrust_fraction", {"kind": "motor_failure", "vehicle": 1, "at_s": 1, "motor": 1, "thrust_fraction": 1.5},
     "faults.0.thrust_fraction: must be <= 1"),
    ("crash_duration", {"kind": "vehicle_crash", "vehicle": 1, "at_s": 1, "duration_s": 3},
     "faults.0.duration_s: a vehicle_crash does not end"),
    ("battery_remaining", {"kind": "battery_drop", "vehicle": 1, "at_s": 1, "remaining": -0.1},
     "faults.0.remaining: must be >= 0"),
    ("battery_no_remaining", {"kind": "battery_drop", "vehicle": 1, "at_s": 1}, "faults.0.remaining: required"),
    ("gust_vehicle", {"kind": "wind_gust", "vehicle": 1, "at_s": 1, "duration_s": 2, "vector_ned_mps": [1, 0, 0]},
     "faults.0.vehicle: unknown key"),
    ("gust_duration", {"kind": "wind_gust", "at_s": 1, "vector_ned_mps": [1, 0, 0]},
     "faults.0.duration_s: required field is missing"),
    ("glitch_offset", {"kind": "gps_glitch", "vehicle": 1, "at_s": 1, "duration_s": 2, "offset_ned_m": [1, 0]},
     "faults.0.offset_ned_m"),
    ("blackout_master", {"kind": "radio_blackout", "vehicle": 0, "at_s": 1}, "faults.0.vehicle: radio_blackout is for a follower"),
    ("unknown_field", {**GPS, "sats": 3}, "faults.0.sats: unknown key"),
]


@pytest.mark.parametrize(("case", "fault", "expected"), BAD, ids=[c[0] for c in BAD])
def test_bad_fault_is_a_clear_error_with_exit_2(case: str, fault: object, expected: str, tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / f"{case}.yaml"
    # A good fault first: the error must name the second entry.
    path.write_text(_with_faults({"kind": "radio_blackout", "vehicle": 2, "at_s": 0.0}, fault))
    with pytest.raises(MissionError):
        load_mission(path)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert expected.replace("faults.0.", "faults.1.") in err, err
    assert str(path) in err and "Traceback" not in err


def test_faults_not_a_list(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data = yaml.safe_load(BASE)
    data["faults"] = {"kind": "gps_loss"}
    path = tmp_path / "notlist.yaml"
    path.write_text(yaml.safe_dump(data))
    assert main(["validate", str(path)]) == 2
    assert "faults: Input should be a valid tuple" in capsys.readouterr().err


def test_validate_process_exit_2_on_a_bad_fault(tmp_path: Path) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text(_with_faults({"kind": "gps_loss", "vehicle": 9, "at_s": -1.0}))
    proc = subprocess.run([sys.executable, "-m", "fieldbci", "validate", str(path)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "faults.0.at_s: must be >= 0" in proc.stderr and "Traceback" not in proc.stderr
