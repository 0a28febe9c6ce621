"""`fieldbci bench radio`: the mission's link simulated against its closed forms, end to end."""

from __future__ import annotations

import json

import pytest

from fieldbci.cli import main


def test_bench_radio_figures_agree_with_the_closed_forms(capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["bench", "radio", "--links", "200", "--packets", "400", "--distance", "4",
               "--burst", '{"good_to_bad_hz": 1.0, "bad_to_good_hz": 2.0, "bad_loss": 0.9}',
               "--extra-loss", "0.2", "--latency", "0.05", "--jitter", "0.01", "--json"])
    assert rc == 0
    f = json.loads(capsys.readouterr().out)
    for fig in (f["outage"], f["total_loss"], f["burst"]["stationary_loss"], f["burst"]["mean_burst_packets"]):
        mean, se = fig["simulated"]
        assert se > 0.0 and abs(mean - fig["analytic"]) < 4 * se, fig
    assert f["outage"]["analytic"] == pytest.approx(0.4719, abs=1e-4)  # 47 % at 4 m (docs/radio.md)
    assert f["extra_loss"]["simulated_among_passed"] == pytest.approx(0.2, abs=0.01)
    assert f["burst"]["stationary_loss"]["analytic"] == pytest.approx(0.9 / 3)
    d = f["delay"]
    assert 0.04 <= d["extra_min_s"] < 0.041 and 0.059 < d["extra_max_s"] <= 0.06
    assert d["extra_mean_s"] == pytest.approx(0.05, abs=3e-4)
    assert d["delivered_mean_s"] == pytest.approx(d["eq8_mean_s"] + d["extra_mean_s"], abs=3e-4)
    assert f["speed"]["packets_per_cpu_s"] > 0.0


@pytest.mark.parametrize("args, msg", [
    (["--burst", '{"bad_loss": 2}'], "radio.burst.bad_loss"),
    (["--burst", "{"], "--burst is not JSON"),
    (["--jitter", "-1"], "radio.jitter_s"),
    (["--links", "1"], "--links and --packets"),
])
def test_bench_radio_bad_input_exits_2(args: list[str], msg: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "radio", *args]) == 2
    assert msg in capsys.readouterr().err
