"""The numpy surrogate: physics sanity, batching, and agreement with JSBSim on a spiral."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fieldbci.core.frames import euler_to_quaternion, quaternion_to_euler
from fieldbci.dynamics.controller import Mode
from fieldbci.dynamics.surrogate import Surrogate
from fieldbci.dynamics.swarm import JSBSimSwarm
from fieldbci.mission import parse_mission
from fieldbci.mission.guidance import MasterGuidance

REPO = Path(__file__).resolve().parents[2]


def test_quaternion_round_trip() -> None:
    rpy = np.array([[0.1, -0.2, 3.0], [-0.5, 0.3, -1.0], [0.0, 0.0, 0.0]])
    np.testing.assert_allclose(quaternion_to_euler(euler_to_quaternion(rpy)), rpy, atol=1e-12)


def test_hover_is_an_equilibrium_and_freefall_is_g() -> None:
    s = Surrogate(2)
    s.reset(np.array([[0.0, 0.0, -10.0], [5.0, 0.0, -50.0]]))
    s.controller.disarm(1)  # motors off in the air: it falls
    s.step(400)  # 1 s
    st = s.state()
    assert np.linalg.norm(st.pos_ned_m[0] - [0.0, 0.0, -10.0]) < 0.01
    assert st.accel_frd_mps2[0, 2] == pytest.approx(-9.807, abs=0.02)  # hovering: -g on body z
    # Rotors spin down over ~0.1 s and drag grows to ~0.55 m/s^2 at 9 m/s, so the fall is
    # a little short of g t^2 / 2 = 4.9 m and g t = 9.8 m/s.
    assert 4.4 < st.pos_ned_m[1, 2] + 50.0 < 4.9
    assert 9.0 < st.vel_ned_mps[1, 2] < 9.6
    assert 120.0 < st.propulsion_power_w[0] < 160.0  # JSBSim hovers on about 142 W


def test_batch_members_are_independent() -> None:
    one = Surrogate(1)
    many = Surrogate(64)
    one.reset(np.array([[0.0, 0.0, -20.0]]))
    many.reset(np.tile([0.0, 0.0, -20.0], (64, 1)))
    cmds = np.random.default_rng(3).normal(0.0, 4.0, (64, 3))
    cmds[7] = [6.0, -3.0, -1.0]
    for _ in range(40):
        one.step(20, vel_cmd_ned_mps=cmds[7:8], yaw_cmd_rad=np.array([0.5]))
        many.step(20, vel_cmd_ned_mps=cmds, yaw_cmd_rad=np.full(64, 0.5))
    np.testing.assert_allclose(many.pos[7], one.pos[0], atol=1e-9)
    assert many.controller.mode(7) == Mode.VELOCITY
    # And the command was flown: 2 s at up to 6 m/s.
    assert np.linalg.norm(one.vel[0] - [6.0, -3.0, -1.0]) < 0.3


def test_surrogate_flies_the_spiral_within_5_cm_of_jsbsim() -> None:
    """Master guidance along spiral_5's whole spiral, on JSBSim and on the surrogate.

    The hovers are cut to 1 s (the spiral is the same) to keep the test short.

    JSBSim takes off and hovers at the spiral start; the surrogate starts from that exact
    state (position, velocity, attitude, rates, rotor speeds, controller integrators);
    then each flies the guidance in its own closed loop at 20 Hz.
    """
    text = (REPO / "missions" / "spiral_5.yaml").read_text().replace("hover_s: 10.0", "hover_s: 1.0")
    mission = parse_mission(text)
    swarm = JSBSimSwarm(mission)
    ctl = swarm.controller
    start = mission.spiral.position_ned(np.array([0.0]))[0]
    yaw0 = float(mission.spiral.heading_rad(np.array([0.0]))[0])
    ctl.arm(0)
    ctl.set_position(0, start, yaw_rad=yaw0)
    swarm.step(400 * 15)
    s = swarm.state()
    fdm = swarm.vehicles[0].fdm
    rps = np.array([[fdm[f"propulsion/engine[{i}]/propeller-rpm"] / 60.0 for i in range(4)]])
    sur = Surrogate(1, home=mission.home)
    sur.reset(s.pos_ned_m[:1], vel_ned_mps=s.vel_ned_mps[:1], rpy_rad=s.rpy_rad[:1],
              rates_frd_radps=s.rates_frd_radps[:1], rotor_rps=rps)
    sur.controller.vel_int[0] = ctl.vel_int[0]
    sur.u_prev[0] = ctl.motor_cmd[0]
    g_j, g_s = MasterGuidance(mission, 1), MasterGuidance(mission, 1)
    settled = np.array([True])
    dist, speed = [], []
    t_s = 0.0
    for _ in range(20 * 150):
        o_j = g_j.step(t_s, 0.05, swarm.state().pos_ned_m[:1], settled)
        o_s = g_s.step(t_s, 0.05, sur.pos, settled)
        if o_j.finished[0] and o_s.finished[0]:
            break
        ctl.set_velocity(0, o_j.vel_cmd_ned_mps[0], float(o_j.yaw_cmd_rad[0]))
        sur.step(20, vel_cmd_ned_mps=o_s.vel_cmd_ned_mps, yaw_cmd_rad=o_s.yaw_cmd_rad)
        swarm.step(20)
        t_s += 0.05
        dist.append(float(np.linalg.norm(swarm.state().pos_ned_m[0] - sur.pos[0])))
        speed.append(float(np.linalg.norm(sur.vel[0])))
    d = np.array(dist)
    assert t_s > 40.0 and max(speed) > 8.5  # the whole spiral at cruise speed was flown
    assert d.mean() < 0.05 and d.max() < 0.20, f"mean {d.mean():.4f} m, max {d.max():.4f} m"
