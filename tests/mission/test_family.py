"""Mission families: shipped families generate valid missions, by seed, byte for byte; bad
families are clear errors (exit 2, field path, no traceback); infeasible draws are redrawn."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from fieldbci.api import generate_missions
from fieldbci.cli import main
from fieldbci.mission import load_mission
from fieldbci.mission.family import FamilyError, generate, load_family, parse_family, slot_losses
from fieldbci.mission.schema import SLOT_OFFSETS_FRD

REPO = Path(__file__).resolve().parents[2]
FAMILIES = REPO / "missions" / "families"
TINY = Path(__file__).parent / "data" / "tiny_family.yaml"


@pytest.mark.parametrize(("name", "followers"), [("spiral_5", 5), ("spiral_8", 8)])
def test_fifty_missions_of_each_shipped_family_validate_and_span_the_ranges(
    name: str, followers: int, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rc = main(["missions", "generate", str(FAMILIES / f"{name}.yaml"), "--n", "50", "--seed", "3",
               "--out", str(tmp_path)])
    out = capsys.readouterr().out
    assert rc == 0
    files = sorted(tmp_path.glob("*.yaml"))
    assert [f.name for f in files] == [f"{name}-s3-{i:03d}.yaml" for i in range(50)]
    assert main(["validate", *map(str, files)]) == 0
    assert capsys.readouterr().out.count(": ok: ") == 50
    assert f"50 missions from family {name} (seed 3)" in out
    ms = [load_mission(f) for f in files]
    assert all(m.name == f.stem for m, f in zip(ms, files, strict=True))
    assert {m.n_followers for m in ms} == {followers}
    for m in ms:
        assert len(set(m.swarm.slots)) == followers and set(m.swarm.slots) <= set(SLOT_OFFSETS_FRD)
        assert 3.0 <= m.swarm.slot_spacing_m <= 4.0
        assert 5.0 <= m.path.cruise_speed_mps <= 10.0
        sp = m.path.spiral
        assert min(sp.start_radius_m, sp.end_radius_m) >= 15.0
        assert 1 <= len(m.path.hover_points) <= 6 and m.path.hover_points[-1].at == 1.0
        assert math.hypot(*m.environment.wind_ned_mps[:2]) <= 4.0 + 0.01
        assert 0.0 <= m.environment.gust_std_mps <= 1.0
        assert 0.2 <= m.sensors.gps_noise_m <= 0.5
        assert 5.0 <= m.radio.broadcast_hz <= 10.0
        loss = slot_losses(m)
        assert loss.min() >= 0.10 and loss.max() <= 0.60
        assert m.radio.burst is not None and 0.0 <= m.radio.latency_s <= 0.05
    # The draws really range: climbs and descents, tight and wide turns, diagonal/corner slots.
    climbs = [m.path.spiral.end_alt_m - m.path.spiral.start_alt_m for m in ms]
    assert min(climbs) < -5.0 and max(climbs) > 5.0
    radii = [min(m.path.spiral.start_radius_m, m.path.spiral.end_radius_m) for m in ms]
    assert min(radii) < 20.0 and max(radii) > 40.0
    slots = {s for m in ms for s in m.swarm.slots}
    assert {"back_left", "front_right", "back_left_down", "back_right_up"} <= slots
    assert {len(m.path.hover_points) for m in ms} >= {1, 6}
    assert max(m.path.cruise_speed_mps for m in ms) > 9.0 and min(m.path.cruise_speed_mps for m in ms) < 6.0


def test_same_seed_same_bytes_other_seed_other_bytes(tmp_path: Path) -> None:
    fam = FAMILIES / "spiral_5.yaml"
    a = [m.yaml_text for m in generate_missions(fam, 8, 21, out_dir=tmp_path / "a")]
    b = [m.yaml_text for m in generate_missions(fam, 8, 21, out_dir=tmp_path / "b")]
    c = [m.yaml_text for m in generate_missions(fam, 8, 22)]
    assert [p.read_bytes() for p in sorted((tmp_path / "a").iterdir())] == \
        [p.read_bytes() for p in sorted((tmp_path / "b").iterdir())]
    assert a == b
    assert all(x != y for x, y in zip(a, c, strict=True))
    assert (tmp_path / "a" / "spiral_5-s21-003.yaml").read_text() == a[3]
    # Mission i has its own stream: a shorter run is a prefix of a longer one.
    assert [m.yaml_text for m in generate_missions(fam, 3, 21)] == a[:3]
    assert "name: spiral_5-s21-000\n" in a[0] and "seed 21" in a[0]


def test_a_family_link_timeout_is_copied_into_every_mission_and_draws_nothing(tmp_path: Path) -> None:
    """`swarm.link_timeout_s` in a family is how the swarm is flown (the link-loss fallback), not a
    condition: every mission carries it, and the same seed draws the very same missions with or
    without it (no random draw is spent on it)."""
    data = yaml.safe_load((FAMILIES / "spiral_8.yaml").read_text())
    with_lt = {**data, "swarm": {**data["swarm"], "link_timeout_s": 1.5}}
    without = {**data, "swarm": {k: v for k, v in data["swarm"].items() if k != "link_timeout_s"}}
    (tmp_path / "with.yaml").write_text(yaml.safe_dump(with_lt))
    (tmp_path / "without.yaml").write_text(yaml.safe_dump(without))
    a = list(generate_missions(tmp_path / "with.yaml", 6, 5))
    b = list(generate_missions(tmp_path / "without.yaml", 6, 5))
    assert [m.swarm.link_timeout_s for m in a] == [1.5] * 6
    assert [m.swarm.link_timeout_s for m in b] == [None] * 6
    assert "link_timeout_s" not in b[0].yaml_text and "link_timeout_s: 1.5" in a[0].yaml_text
    for x, y in zip(a, b, strict=True):
        cleared = x.spec.model_copy(update={"swarm": x.swarm.model_copy(update={"link_timeout_s": None})})
        assert cleared == y.spec


def test_a_family_collision_prevention_is_copied_into_every_mission_and_draws_nothing() -> None:
    """`swarm.collision_prevention_m` is how the swarm is flown, as the link timeout: the shipped
    families set it, and without it the same seed draws the very same missions."""
    text = (FAMILIES / "spiral_5.yaml").read_text()
    data = yaml.safe_load(text)
    cp = data["swarm"]["collision_prevention_m"]
    assert isinstance(cp, float) and cp > data["swarm"]["min_separation_m"]
    without = yaml.safe_dump({**data, "swarm": {k: v for k, v in data["swarm"].items() if k != "collision_prevention_m"}})
    a = generate(parse_family(text), 4, 5).missions
    b = generate(parse_family(without), 4, 5).missions
    assert [m.swarm.collision_prevention_m for m in a] == [cp] * 4
    assert [m.swarm.collision_prevention_m for m in b] == [None] * 4
    assert "collision_prevention_m" not in b[0].yaml_text and f"collision_prevention_m: {cp}" in a[0].yaml_text
    for x, y in zip(a, b, strict=True):
        cleared = x.spec.model_copy(update={"swarm": x.swarm.model_copy(update={"collision_prevention_m": None})})
        assert cleared == y.spec


def test_cli_writes_the_same_bytes_as_the_api(tmp_path: Path) -> None:
    assert main(["missions", "generate", str(TINY), "--n", "4", "--seed", "9", "--out", str(tmp_path)]) == 0
    texts = [m.yaml_text for m in generate_missions(TINY, 4, 9)]
    assert [p.read_text() for p in sorted(tmp_path.glob("*.yaml"))] == texts


def _speed_family(extra: str = "") -> str:
    # Radius 15 m, left/right slots 4 m out: the outer follower flies v * 19 / 15, which must
    # stay <= 11 m/s, so every draw above 8.68 m/s (27 % of 5..10 m/s) is rejected: above
    # 9.22 m/s already because the master would bank more than 30 degrees.
    return f"""
family: speedy
swarm: {{followers: 2, slots: [left, right], slot_spacing_m: 4.0}}
path:
  spiral: {{start_radius_m: 15.0, end_radius_m: 15.0, turns: 0.5, start_alt_m: 15.0, end_alt_m: 15.0}}
  cruise_speed_mps: {{min: 5.0, max: 10.0}}
{extra}"""


def test_infeasible_draws_are_redrawn_and_counted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fam = tmp_path / "speedy.yaml"
    fam.write_text(_speed_family())
    gen = generate(load_family(fam), 40, 5)
    v_max = 11.0 * 15.0 / 19.0
    speeds = [m.path.cruise_speed_mps for m in gen.missions]
    assert max(speeds) <= v_max + 0.05 and min(speeds) < 6.0
    # Accepted with p = 0.73: about 40 * 0.27 / 0.73 = 15 redraws expected; 3 sigma bounds.
    assert 4 <= gen.redraws <= 32
    why = gen.redraw_reasons
    assert set(why) == {"bank", "outer_follower"} and sum(why.values()) == gen.redraws
    assert main(["missions", "generate", str(fam), "--n", "40", "--seed", "5", "--out", str(tmp_path / "o")]) == 0
    expected = f"redrew {gen.redraws} infeasible draws (bank {why['bank']}, outer_follower {why['outer_follower']})"
    assert expected in capsys.readouterr().out


def test_impossible_family_is_a_clear_error_after_the_cap(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fam = tmp_path / "fast.yaml"
    fam.write_text(_speed_family("generator: {max_redraws: 30}").replace("{min: 5.0, max: 10.0}", "{min: 14.0, max: 15.0}"))
    with pytest.raises(FamilyError, match="impossible geometry or radio: no flyable mission in 30 draws"):
        generate(load_family(fam), 2, 0)
    assert main(["missions", "generate", str(fam), "--n", "2", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "bank: 30 draws" in err and "needs" in err
    assert not (tmp_path / "o").exists()  # nothing written


BASE = (TINY).read_text() if TINY.exists() else ""


def _edit(path: str, value: object) -> str:
    data = yaml.safe_load(BASE)
    keys = path.split(".")
    cur = data
    for k in keys[:-1]:
        cur = cur.setdefault(k, {})
    if value is _DELETE:
        del cur[keys[-1]]
    else:
        cur[keys[-1]] = value
    return yaml.safe_dump(data, sort_keys=False)


_DELETE = object()

BAD = [
    ("min above max", "path.cruise_speed_mps", {"min": 9.0, "max": 6.0}, "path.cruise_speed_mps.min: 9 is above max 6"),
    ("unknown key", "path.spiral.radius_m", 20.0, "path.spiral.radius_m: unknown key"),
    ("unknown key in a range", "path.turns_x", {"min": 1, "mx": 2}, "path.turns_x: unknown key"),
    ("range key typo", "path.spiral.turns", {"min": 0.1, "mx": 0.2}, "path.spiral.turns.mx: unknown key"),
    ("empty choice list", "radio.broadcast_hz", {"choice": []}, "radio.broadcast_hz.choice: empty list"),
    ("wrong type", "swarm.slot_spacing_m", "three", "swarm.slot_spacing_m: must be a number"),
    ("wrong type in a choice", "radio.broadcast_hz", {"choice": [5.0, "fast"]}, "radio.broadcast_hz.choice.1: must be a number"),
    ("unknown slot", "swarm.slots", ["left", "sideways"], "swarm.slots.1: "),
    ("negative spacing", "swarm.slot_spacing_m", {"min": -1.0, "max": 3.0}, "swarm.slot_spacing_m.min: must be > 0"),
    ("followers above the slot set", "swarm.followers", {"min": 2, "max": 6}, "swarm.followers: up to 6 followers"),
    ("repeated slot", "swarm.slots", ["left", "left", "right"], "swarm.slots: slot names must be distinct"),
    ("non-integer followers", "swarm.followers", 2.5, "swarm.followers: must be an integer"),
    ("probability above 1", "radio.extra_loss", {"min": 0.0, "max": 1.5}, "radio.extra_loss.max: must be <= 1"),
    ("bare list is not a range", "path.cruise_speed_mps", [6.0, 9.0], "path.cruise_speed_mps: a list is not a range"),
    ("missing spiral field", "path.spiral.turns", _DELETE, "path.spiral.turns: required field is missing"),
    ("log range from 0", "radio.interference_w", {"min": 0.0, "max": 1e-3, "log": True}, "radio.interference_w.min: a log-uniform"),
    ("loss range upside down", "radio.loss_at_slot", {"min": 0.7, "max": 0.2}, "radio.loss_at_slot.min: 0.7 is above max 0.2"),
    ("bad placement", "path.hover_points", {"count": 2, "placement": "clustered"}, "path.hover_points.placement: must be one of"),
    ("empty slot set", "swarm.slots", [], "swarm.slots: empty slot set"),
    ("drawn link timeout", "swarm.link_timeout_s", {"min": 1.0, "max": 3.0}, "swarm.link_timeout_s: a plain number"),
    ("negative link timeout", "swarm.link_timeout_s", -2.0, "swarm.link_timeout_s: must be a number of seconds > 0"),
    ("drawn collision prevention", "swarm.collision_prevention_m", {"min": 1.0, "max": 2.0},
     "swarm.collision_prevention_m: a plain number of metres"),
    ("zero collision prevention", "swarm.collision_prevention_m", 0, "swarm.collision_prevention_m: must be a number of metres > 0"),
]


@pytest.mark.parametrize(("case", "path", "value", "expected"), BAD, ids=[b[0] for b in BAD])
def test_bad_family_is_a_clear_error_with_exit_2(case: str, path: str, value: object, expected: str,
                                                 tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fam = tmp_path / "bad.yaml"
    fam.write_text(_edit(path, value))
    with pytest.raises(FamilyError) as exc:
        load_family(fam)
    assert expected in str(exc.value), str(exc.value)
    assert main(["missions", "generate", str(fam), "--n", "2", "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert expected in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_bad_family_through_the_real_entry_point_has_no_traceback(tmp_path: Path) -> None:
    fam = tmp_path / "bad.yaml"
    fam.write_text(_edit("path.cruise_speed_mps", {"min": 9.0, "max": 6.0}))
    for argv in (["missions", "generate", str(fam), "--n", "2", "--out", str(tmp_path / "o")],
                 ["sim", str(fam), "--n", "2", "--no-log"]):
        out = subprocess.run([sys.executable, "-m", "fieldbci", *argv], capture_output=True, text=True, timeout=120)
        assert out.returncode == 2, out.stderr
        assert "path.cruise_speed_mps.min: 9 is above max 6" in out.stderr and "Traceback" not in out.stderr


def test_a_mission_file_is_not_a_family_and_yaml_errors_say_where(tmp_path: Path) -> None:
    with pytest.raises(FamilyError, match="not a family file: no top-level `family:` key .this looks like a mission"):
        load_family(REPO / "missions" / "tiny.yaml")
    with pytest.raises(FamilyError, match="not valid YAML at line 2"):
        parse_family("family: x\nswarm: {a: [}\n")


def test_hover_placement_random_keeps_the_gap_and_even_is_even() -> None:
    text = BASE.replace("hover_points: {count: 1, hover_s: {min: 1.0, max: 2.0}}",
                        "hover_points: {count: {min: 3, max: 5}, placement: {choice: [even, random]}, min_gap: 0.1}")
    gen = generate(parse_family(text), 30, 1)
    kinds = set()
    for m in gen.missions:
        ats = np.array([h.at for h in m.path.hover_points])
        assert 3 <= len(ats) <= 5 and ats[-1] == 1.0
        assert ats[0] >= 0.1 - 1e-9 and np.all(np.diff(ats) >= 0.1 - 1e-3)
        kinds.add("even" if np.allclose(ats, np.arange(1, len(ats) + 1) / len(ats), atol=1e-3) else "random")
    assert kinds == {"even", "random"}
