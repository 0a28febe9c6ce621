"""Plots a reader trusts: one colour per vehicle, labels that never overprint, the slot-error
axis scaled to the flight, truncated or incomplete logs said so, the radio over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldbci.headless.runner import run_headless
from fieldbci.mission import load_mission
from fieldbci.scoring.plots import flight_ylim, label_rows, plot_trial, trial_title, vehicle_colour
from fieldbci.scoring.trial import score_data
from fieldbci.telemetry import FlightLog, read_log

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def tiny_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    mission = load_mission(REPO / "missions" / "tiny.yaml")
    path = tmp_path_factory.mktemp("plots") / "tiny.mcap"
    with FlightLog.create(path, mission=mission, seed=4, source="test", policy_algo="expert") as log:
        run_headless(mission, follower_policy="expert", seed=4, log=log)
    return path


def test_label_rows_never_put_two_close_labels_in_one_row() -> None:
    xs = [0.0, 6.0, 16.5, 32.8, 32.8, 33.0, 52.5]
    rows = label_rows(xs, span=55.0, min_gap_frac=0.07)
    assert rows == [0, 0, 0, 0, 1, 2, 0]
    for r in set(rows):
        row_x = [x for x, rr in zip(xs, rows, strict=True) if rr == r]
        assert all(b - a >= 0.07 * 55.0 for a, b in zip(row_x, row_x[1:], strict=False))


def test_flight_scale_title_and_radio_series_of_a_real_flight(tiny_log: Path, tmp_path: Path) -> None:
    scores, series = score_data(read_log(tiny_log), with_series=True)
    assert series is not None and scores["completed"]
    top, worst = flight_ylim(series)
    # On the pad the followers are metres from their slots; in flight, centimetres.
    assert worst > 3.0 and top < 1.0
    assert top >= np.nanmax(series.error_m[(series.t_ns >= series.mission_times.cruise_start_ns)
                                          & (series.t_ns <= series.mission_times.end_ns)])
    n = len(series.radio_t_ns)
    assert n == scores["link"]["transmissions"] and len(series.radio_sinr_db) == n == len(series.radio_distance_m)
    delivered = np.isfinite(series.radio_delay_s)
    assert np.array_equal(delivered, series.radio_delivered)
    assert 2.0 < float(np.median(series.radio_distance_m)) < 4.0  # tiny's slots are 3 m from the master
    assert trial_title(scores) == "tiny / expert / seed 4"
    assert "[TRUNCATED LOG" in trial_title({**scores, "truncated": True})
    assert "[INCOMPLETE" in trial_title({**scores, "completed": False})
    assert vehicle_colour(0) == "black" and len({vehicle_colour(k) for k in range(1, 10)}) == 9
    paths = plot_trial(series, read_log(tiny_log).mission, scores, tmp_path)  # type: ignore[arg-type]
    assert sorted(p.name for p in paths) == ["position_error.png", "radio.png", "separation.png", "trajectories_3d.png"]
    assert all(p.stat().st_size > 20_000 for p in paths)
