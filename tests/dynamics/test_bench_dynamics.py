"""`fieldbci bench dynamics` runs end to end on a tiny budget (no speed asserted here)."""

from __future__ import annotations

import json

import pytest

from fieldbci.cli import main


def test_bench_dynamics_smoke(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bench", "dynamics", "--sim-s", "1", "--sizes", "8,32", "--surrogate-steps", "40", "--workers", "2",
               "--json"])
    assert rc == 0
    figures = json.loads(capsys.readouterr().out)
    js = figures["jsbsim"]
    assert js["vehicles"] == 9 and js["sim_s"] == pytest.approx(1.0)
    assert js["real_time_factor"] > 0.0 and js["still_flying"]
    assert figures["parallel"]["workers"] == 2 and figures["parallel"]["still_flying"]
    assert [s["vehicles"] for s in figures["surrogate"]] == [8, 32]
    assert all(s["steps"] == 40 and s["vehicle_steps_per_s"] > 0.0 for s in figures["surrogate"])
