"""Mission loading and validation: good files load, every bad input names its problem, exit 2."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fieldbci.cli import main
from fieldbci.mission import MissionError, load_mission, parse_mission

REPO = Path(__file__).resolve().parents[2]
BASE = (REPO / "missions" / "tiny.yaml").read_text()


def _with(**edits: object) -> str:
    """The tiny mission with dotted-path edits applied (value None deletes the key)."""
    data = yaml.safe_load(BASE)
    for dotted, value in edits.items():
        keys = dotted.split("__")
        node = data
        for key in keys[:-1]:
            node = node.setdefault(key, {})
        if value is None:
            node.pop(keys[-1], None)
        else:
            node[keys[-1]] = value
    return yaml.safe_dump(data)


def test_shipped_missions_load() -> None:
    m5 = load_mission(REPO / "missions" / "spiral_5.yaml")
    m8 = load_mission(REPO / "missions" / "spiral_8.yaml")
    assert (m5.n_followers, m8.n_followers) == (5, 8)
    assert m5.path.cruise_speed_mps == 9.0
    assert set(m5.swarm.slots) == {"up", "down", "left", "right", "back"}
    for m in (m5, m8):
        assert m.swarm.min_separation_m == 1.5
        pts = np.vstack([np.zeros((1, 3)), m.slot_offsets_frd_m()])
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts)) * 99
        assert d.min() >= 1.5
        assert len(m.path.hover_points) >= 3


def test_cube_corner_slots_are_one_spacing_from_the_master() -> None:
    # spiral_8's three diagonal followers fly as far from the master as the axis slots (in
    # the radio's reach), and no closer than 0.92 spacing to any other slot.
    m8 = load_mission(REPO / "missions" / "spiral_8.yaml")
    off = m8.slot_offsets_frd_m()
    np.testing.assert_allclose(np.linalg.norm(off, axis=1), 3.0)
    corner = dict(zip(m8.swarm.slots, off, strict=True))["back_left_down"]
    np.testing.assert_allclose(corner, np.array([-1.0, -1.0, 1.0]) * 3.0 / np.sqrt(3.0))
    pts = np.vstack([np.zeros((1, 3)), off])
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts)) * 99
    assert d.min() == pytest.approx(3.0 * np.sqrt(2.0 - 2.0 / np.sqrt(3.0)))  # 2.76 m


def test_defaults_fill_every_optional_section() -> None:
    m = parse_mission(BASE)
    assert m.radio.broadcast_hz == 10.0
    assert m.compute.profiles["tx2"].cpu_hz == 2.0e9
    assert m.compute.profiles["nano"].cpu_hz == 1.4e9
    assert m.home.lat_deg == pytest.approx(47.397742)
    assert m.cpu_hz().shape == (4,)


def test_spiral_is_arc_length_parametrised() -> None:
    m = load_mission(REPO / "missions" / "spiral_5.yaml")
    sp = m.spiral
    s = np.linspace(0.0, sp.length_m, 4001)
    steps = np.linalg.norm(np.diff(sp.position_ned(s), axis=0), axis=1)
    # Equal arc-length steps give equal chord lengths (to 0.1 %).
    assert steps.max() / steps.min() < 1.001
    # Closed form of the length: integral of sqrt(r'^2 + r^2 theta'^2 + z'^2) du.
    u = np.linspace(0, 1, 200001)
    sp_ = m.path.spiral
    dr = sp_.end_radius_m - sp_.start_radius_m
    r = sp_.start_radius_m + dr * u
    dth = 2 * math.pi * sp_.turns
    dz = sp_.end_alt_m - sp_.start_alt_m
    length = np.trapezoid(np.sqrt(dr**2 + (r * dth) ** 2 + dz**2), u)
    assert sp.length_m == pytest.approx(length, rel=1e-5)
    start = sp.position_ned(0.0)
    assert start == pytest.approx([30.0, 0.0, -20.0])
    t = sp.tangent_ned(s)
    assert np.linalg.norm(t, axis=1) == pytest.approx(np.ones(len(s)))


def test_slots_rotate_with_heading() -> None:
    from fieldbci.mission.slots import slot_positions_ned

    m = parse_mission(BASE)  # left, right, back at 3 m
    p = slot_positions_ned(np.array([10.0, 0.0, -5.0]), np.array(math.pi / 2), m.slot_offsets_frd_m())
    # Heading east: left is north, right is south, back is west.
    assert p[0] == pytest.approx([13.0, 0.0, -5.0])
    assert p[1] == pytest.approx([7.0, 0.0, -5.0])
    assert p[2] == pytest.approx([10.0, -3.0, -5.0])


# Each case: (id, mission text or a callable making a path, expected substring of the error).
BAD_TEXT: list[tuple[str, str, str]] = [
    ("not_yaml", "name: [unclosed\n  swarm: {", "not valid YAML"),
    ("empty", "", "empty mission file"),
    ("list_top", "- a\n- b\n", "must be a YAML mapping"),
    ("scalar_top", "42\n", "must be a YAML mapping"),
    ("missing_name", _with(name=None), "name: required field is missing"),
    ("missing_followers", _with(swarm__followers=None), "swarm.followers: required field is missing"),
    ("missing_spiral", _with(path__spiral=None), "path.spiral: required field is missing"),
    ("missing_turns", _with(path__spiral__turns=None), "path.spiral.turns: required field is missing"),
    ("unknown_top_key", _with(colour="red"), "colour: unknown key"),
    ("unknown_nested_key", _with(path__spiral__wiggle=1), "path.spiral.wiggle: unknown key"),
    ("followers_string", _with(swarm__followers="five"), "swarm.followers"),
    ("followers_zero", _with(swarm__followers=0, swarm__formation=[]), "swarm.followers: must be >= 1"),
    ("followers_float", _with(swarm__followers=2.5), "swarm.followers"),
    ("turns_zero", _with(path__spiral__turns=0), "path.spiral.turns: must be > 0"),
    ("turns_negative", _with(path__spiral__turns=-1), "path.spiral.turns: must be > 0"),
    ("radius_negative", _with(path__spiral__start_radius_m=-30.0), "path.spiral.start_radius_m: must be > 0"),
    ("speed_zero", _with(path__cruise_speed_mps=0), "path.cruise_speed_mps: must be > 0"),
    ("speed_absurd", _with(path__cruise_speed_mps=300), "path.cruise_speed_mps: must be <= 20"),
    ("hover_at_above_1", _with(path__hover_points=[{"at": 1.5}]), "path.hover_points.0.at: must be <= 1"),
    ("hover_at_negative", _with(path__hover_points=[{"at": -0.1}]), "path.hover_points.0.at: must be >= 0"),
    ("hover_negative_time", _with(path__hover_points=[{"at": 0.5, "hover_s": -3}]), "path.hover_points.0.hover_s: must be >= 0"),
    ("hover_unordered", _with(path__hover_points=[{"at": 0.6}, {"at": 0.4}]), "hover_points: `at` values must be strictly increasing"),
    ("too_many_slots", _with(swarm__formation=["left", "right", "back", "up"]), "swarm.formation: has 4 slot names, swarm.followers is 3"),
    ("unknown_slot", _with(swarm__formation=["left", "right", "sideways"]), "swarm.formation.2: must be one of"),
    ("duplicate_slot", _with(swarm__formation=["left", "left", "back"]), "swarm.formation: slot names must be distinct"),
    ("slots_too_close", _with(swarm__slot_spacing_m=1.0), "closer than swarm.min_separation_m"),
    ("spiral_too_tight", _with(path__spiral__start_radius_m=5.0, path__spiral__end_radius_m=6.0), "deg of bank"),
    ("outside_geofence_radius", _with(geofence={"max_radius_m": 20.0}), "geofence.max_radius_m: path and formation reach"),
    ("above_geofence_alt", _with(geofence={"max_alt_m": 8.0}), "geofence.max_alt_m"),
    ("unknown_compute_profile", _with(swarm__compute={"master": "xavier"}), "swarm.compute.master: unknown compute profile 'xavier'"),
    ("wrong_profile_count", _with(swarm__compute={"followers": ["tx2"]}), "swarm.compute.followers: has 1 profiles"),
    ("nan_value", _with(radio__tx_power_w=float("nan")), "radio.tx_power_w"),
    ("center_wrong_length", _with(path__spiral__center_ned_m=[1.0, 2.0, 3.0]), "path.spiral.center_ned_m"),
    ("string_for_number", _with(path__spiral__turns="lots"), "path.spiral.turns"),
    ("wrong_section_type", _with(radio="loud"), "radio"),
    ("latitude_range", _with(home={"lat_deg": 123.0}), "home.lat_deg: must be <= 90"),
    ("too_low", _with(path__spiral__start_alt_m=1.0, path__spiral__end_alt_m=1.0), "keep it above 2 m"),
]


@pytest.mark.parametrize(("case", "text", "expected"), BAD_TEXT, ids=[c[0] for c in BAD_TEXT])
def test_bad_mission_text_is_a_clear_error(case: str, text: str, expected: str, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    with pytest.raises(MissionError):
        load_mission(path)
    rc = main(["validate", str(path)])
    err = capsys.readouterr().err
    assert rc == 2
    assert expected in err, err
    assert str(path) in err
    assert "Traceback" not in err


def test_bad_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81garbage")
    cases = {
        str(tmp_path / "missing.yaml"): "no such file",
        str(tmp_path): "is a directory",
        str(binary): "not a text file",
    }
    for path, expected in cases.items():
        rc = main(["validate", path])
        err = capsys.readouterr().err
        assert rc == 2
        assert expected in err and path in err


def test_every_error_is_listed_at_once(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "many.yaml"
    path.write_text(_with(path__spiral__turns=0, radio__bandwidth_hz=-1, bogus=1))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    for expected in ("path.spiral.turns: must be > 0", "radio.bandwidth_hz: must be > 0", "bogus: unknown key"):
        assert expected in err


def test_validate_cli_process_good_and_bad(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text(_with(path__spiral__turns=0))
    good = subprocess.run(
        [sys.executable, "-m", "fieldbci", "validate", str(REPO / "missions" / "spiral_5.yaml"),
         str(REPO / "missions" / "spiral_8.yaml")],
        capture_output=True, text=True, timeout=60,
    )
    assert good.returncode == 0, good.stderr
    lines = good.stdout.strip().splitlines()
    assert len(lines) == 2 and "5 followers" in lines[0] and "8 followers" in lines[1]
    proc = subprocess.run(
        [sys.executable, "-m", "fieldbci", "validate", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert "path.spiral.turns: must be > 0" in proc.stderr
    assert "Traceback" not in proc.stderr
