"""One channel, three callers: the same seed and the same distances give the same packets
through the POMDP env, the SITL trial's RadioWorld and the headless runner (real JSBSim,
a real MCAP log), with every radio feature switched on."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

from fieldbci.core.records import MasterBroadcast
from fieldbci.headless.runner import run_headless
from fieldbci.learning.env import EnvConfig, FormationEnv
from fieldbci.mission import Mission, parse_mission
from fieldbci.radio.broadcast import BroadcastLinks
from fieldbci.radio.channel import RADIO_STREAM, Packets
from fieldbci.scoring.trial import score_log
from fieldbci.telemetry import FlightLog, read_log
from fieldbci.trial.world import RadioWorld, TruthRecorder

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
LINK = """
radio:
  extra_loss: 0.1
  burst: {good_to_bad_hz: 0.5, bad_to_good_hz: 1.0, bad_loss: 0.9}
  latency_s: 0.03
  jitter_s: 0.02
"""


@pytest.fixture(scope="module")
def lossy() -> Mission:
    return parse_mission((MISSIONS / "tiny.yaml").read_text() + LINK, source="tiny+link")


class RecordingLog:
    def __init__(self) -> None:
        self.radio_msgs: list[dict[str, Any]] = []

    def radio(self, t_ns: int, sender: int, receiver: int, **kw: Any) -> None:
        self.radio_msgs.append({"t_ns": t_ns, "receiver": receiver, **kw})


def _msg(t_ns: int) -> MasterBroadcast:
    return MasterBroadcast(t_ns, (0.0, 0.0, -10.0), (1.0, 0.0, 0.0), 0.0, (1.0, 0.0, 0.0), 0)


def _env_packets(mission: Mission, seed: int, steps: int) -> tuple[list[tuple[int, np.ndarray, Packets]], list[tuple[int, np.ndarray]]]:
    """Fly one env (E = 1) with random actions; every send (t_ns, distances, packets) and
    the sent time of each follower's newest broadcast after each step."""
    env = FormationEnv(mission, EnvConfig(n_envs=1, horizon_steps=10_000, seed=seed, random_start=False))
    sends: list[tuple[int, np.ndarray, Packets]] = []
    real_send = env.channel.send

    def recording_send(t_ns: Any, distance_m: Any, where: Any = None, payload: Any = None) -> Packets:
        pk = real_send(t_ns, distance_m, where, payload)
        sends.append((int(np.asarray(t_ns).ravel()[0]), np.asarray(distance_m, dtype=float).copy(), pk))
        return pk

    env.channel.send = recording_send  # type: ignore[method-assign]
    env.reset()
    newest: list[tuple[int, np.ndarray]] = []
    rng = np.random.default_rng(0)
    for _ in range(steps):
        env.step(env.expert_action + rng.normal(0.0, 1.0, size=(1, mission.n_followers, 3)))
        newest.append((int(round(env.t_s[0] * 1e9)), env.channel.newest_sent_ns[0].copy()))
    return sends, newest


def test_env_sitl_radioworld_and_broadcast_links_give_the_same_packets(lossy: Mission) -> None:
    seed, n = 21, lossy.n_followers
    sends, newest = _env_packets(lossy, seed, steps=300)
    assert len(sends) == 151  # 10 Hz over 15 s, t = 0 included
    env_ok = np.stack([pk.delivered for _, _, pk in sends])
    # Every feature acted: outages, extra-loss and burst drops, late arrivals.
    causes = {pk.drop_cause(i) for _, _, pk in sends for i in range(n)}
    assert causes == {None, "outage", "extra_loss", "burst"}
    assert all(pk.extra_delay_s.min() > 0.009 for _, _, pk in sends)

    # The SITL trial's radio: distances through the truth positions it reads.
    log = RecordingLog()
    truth = TruthRecorder(lossy.n_vehicles, None, speed=1.0)
    world = RadioWorld(lossy, truth, log, seed=seed)
    # The headless runner's class, seeded as the env and the SITL world seed theirs.
    links = BroadcastLinks(n, lossy.radio, [seed, RADIO_STREAM])
    for t_ns, d, pk in sends:
        pos = np.zeros((n + 1, 3))
        pos[1:, 0] = d
        truth.on_step(SimpleNamespace(t_ns=t_ns, pos_ned_m=pos, rpy_rad=np.zeros((n + 1, 3))))
        world.broadcast(t_ns, _msg(t_ns))
        pk2 = links.send(_msg(t_ns), d)
        np.testing.assert_array_equal(pk2.delivered, pk.delivered)
        np.testing.assert_array_equal(pk2.delay_s, pk.delay_s)
        assert pk2.burst_bad is not None and pk.burst_bad is not None
        np.testing.assert_array_equal(pk2.burst_bad, pk.burst_bad)
    world_ok = np.array([m["delivered"] for m in log.radio_msgs]).reshape(-1, n)
    np.testing.assert_array_equal(world_ok, env_ok)
    world_delay = np.array([m["delay_s"] for m in log.radio_msgs]).reshape(-1, n)
    env_delay = np.stack([pk.delay_s for _, _, pk in sends])
    np.testing.assert_array_equal(world_delay[env_ok], env_delay[env_ok])
    assert [m["drop"] for m in log.radio_msgs] == [pk.drop_cause(i) for _, _, pk in sends for i in range(n)]
    # What each follower holds: the same newest broadcast in the env and the SITL world.
    for t_ns, sent_ns in newest[::7]:
        for i in range(n):
            b = world.newest(i, t_ns)
            assert (b.t_sent_ns if b is not None else -1) == sent_ns[i]
    # A different seed is a different packet sequence.
    other, _ = _env_packets(lossy, seed + 1, steps=300)
    assert not np.array_equal(np.stack([pk.delivered for _, _, pk in other]), env_ok)


def test_headless_runner_packets_are_the_channel_seeded_by_the_trial(lossy: Mission, tmp_path: Path) -> None:
    """The headless runner on JSBSim, logged: replaying its logged distances through a channel
    seeded as the runner seeds its radio gives the logged packets back, and the log scores
    without an energy mismatch (drops after the SINR draw cost eq. 9 at the drawn rate)."""
    seed = 4
    path = tmp_path / "lossy.mcap"
    with FlightLog.create(path, mission=lossy, seed=seed, source="test", policy_algo="expert") as flog:
        res = run_headless(lossy, follower_policy="expert", seed=seed, log=flog)
    assert res.completed
    radio = read_log(path).topic("/radio")
    n = lossy.n_followers
    t = radio.t_ns.reshape(-1, n)[:, 0]
    d = radio.scalars("distance_m").reshape(-1, n)
    ok = radio.scalars("delivered") > 0.5
    assert len(t) > 100
    links = BroadcastLinks(n, lossy.radio, np.random.SeedSequence(seed).spawn(4)[0])
    replay = [links.send(_msg(int(tk)), dk) for tk, dk in zip(t, d, strict=True)]
    np.testing.assert_array_equal(np.concatenate([p.delivered for p in replay]), ok)
    drops = [m["drop"] for m in radio.messages]
    assert drops == [p.drop_cause(i) for p in replay for i in range(n)]
    assert {"outage", "extra_loss", "burst"} <= set(drops)
    delay = radio.scalars("delay_s")
    np.testing.assert_allclose(delay[ok], np.concatenate([p.delay_s for p in replay])[ok], rtol=0, atol=0)
    assert res.delivery_ratio == pytest.approx(float(ok.mean()), abs=1e-12)
    score = score_log(path)
    assert not any("energy" in w for w in score["warnings"]), score["warnings"]
    assert score["link_delay_s"] == pytest.approx(float(delay[ok].mean()), rel=1e-6)
    assert score["link_delay_s"] > 0.025  # the mission's 30 ms latency is in the delay


def test_training_extra_loss_is_the_missions_extra_loss(lossy: Mission) -> None:
    """`EnvConfig.extra_loss_prob` composes with `radio.extra_loss` as a second independent drop,
    and training with --extra-loss p on a mission is the same link, draw for draw, as training
    on that mission with `radio.extra_loss: p` written in: what JSBSim and SITL then fly."""
    tiny = parse_mission((MISSIONS / "tiny.yaml").read_text(), source="tiny")
    in_file = parse_mission((MISSIONS / "tiny.yaml").read_text() + "radio: {extra_loss: 0.3}\n", source="tiny+0.3")
    a = FormationEnv(tiny, EnvConfig(n_envs=8, horizon_steps=60, seed=3, extra_loss_prob=0.3))
    b = FormationEnv(in_file, EnvConfig(n_envs=8, horizon_steps=60, seed=3))
    oa, ob = a.reset(), b.reset()
    for _ in range(80):
        oa, ob = a.step(a.expert_action).obs, b.step(b.expert_action).obs
    np.testing.assert_array_equal(oa, ob)
    np.testing.assert_array_equal(a.n_delivered, b.n_delivered)
    assert 0.4 < 1.0 - a.channel.delivery_ratio < 0.6  # ~27 % outage, then 30 % of the rest
    both = FormationEnv(in_file, EnvConfig(n_envs=1, seed=0, extra_loss_prob=0.5))
    assert both.radio.extra_loss == pytest.approx(1.0 - 0.7 * 0.5)
    assert lossy.radio.extra_loss == 0.1 and FormationEnv(lossy, EnvConfig(n_envs=1)).radio == lossy.radio
