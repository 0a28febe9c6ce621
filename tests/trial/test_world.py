"""The trial's radio world and truth recorder, on synthetic states (no network)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np

from fieldbci.core.records import MasterBroadcast
from fieldbci.mission import load_mission
from fieldbci.radio.link import outage_probability
from fieldbci.trial.world import RadioWorld, TruthRecorder

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


class RecordingLog:
    def __init__(self) -> None:
        self.radio_msgs: list[dict] = []
        self.truth_calls: list[tuple[int, int]] = []

    def radio(self, t_ns: int, sender: int, receiver: int, **kw: object) -> None:
        self.radio_msgs.append({"t_ns": t_ns, "sender": sender, "receiver": receiver, **kw})

    def truth(self, t_ns: int, k: int, state: object) -> None:
        self.truth_calls.append((t_ns, k))


def _state(t_ns: int, pos: np.ndarray) -> SimpleNamespace:
    return SimpleNamespace(t_ns=t_ns, pos_ned_m=pos, rpy_rad=np.zeros_like(pos))


def _msg(t_ns: int) -> MasterBroadcast:
    return MasterBroadcast(t_ns, (0.0, 0.0, -10.0), (1.0, 0.0, 0.0), 0.0, (1.0, 0.0, 0.0), 0)


def test_truth_recorder_logs_at_50_hz_and_keeps_the_clock() -> None:
    log = RecordingLog()
    rec = TruthRecorder(3, log, speed=5.0)
    pos = np.zeros((3, 3))
    for i in range(1, 401):  # one second at 400 Hz
        rec.on_step(_state(i * 2_500_000, pos))
    assert rec.now_ns() == 1_000_000_000
    ticks = sorted({t for t, _ in log.truth_calls})
    # The first step is logged at once, then every 20 ms of sim time on the 50 Hz grid.
    assert ticks[0] == 2_500_000
    assert ticks[1:] == [20_000_000 * i for i in range(1, 51)]
    assert len(log.truth_calls) == 3 * 51


def test_radio_loss_matches_outage_probability_and_delivery_is_delayed() -> None:
    mission = load_mission(MISSIONS / "tiny.yaml")
    log = RecordingLog()
    rec = TruthRecorder(mission.n_vehicles, None, speed=1.0)
    d_m = np.array([3.0, 6.0, 12.0])
    pos = np.zeros((4, 3))
    pos[1:, 0] = d_m
    rec.on_step(_state(0, pos))
    radio = RadioWorld(mission, rec, log, seed=3)
    n = 4000
    for i in range(n):
        radio.broadcast(i * 100_000_000, _msg(i * 100_000_000))
    got = np.zeros(3)
    for m in log.radio_msgs:
        got[m["receiver"] - 1] += m["delivered"]
    expected = 1.0 - outage_probability(d_m, mission.radio)
    ratio = got / n
    # Binomial standard error at n=4000 is < 0.008; 4 sigma.
    assert np.all(np.abs(ratio - expected) < 0.032), (ratio, expected)
    assert ratio[0] > ratio[2]  # farther followers lose more

    # Delivery happens `delay_s` after sending, never before.
    radio2 = RadioWorld(mission, rec, log, seed=5)
    log.radio_msgs.clear()
    t_send = 10_000_000_000
    while True:
        radio2.broadcast(t_send, _msg(t_send))
        first = log.radio_msgs[0]
        if first["delivered"]:
            break
        log.radio_msgs.clear()
        t_send += 100_000_000
    delay_ns = int(round(first["delay_s"] * 1e9))
    assert delay_ns > 0
    assert radio2.newest(0, t_send + delay_ns - 1) is None
    b = radio2.newest(0, t_send + delay_ns)
    assert b is not None and b.t_sent_ns == t_send
