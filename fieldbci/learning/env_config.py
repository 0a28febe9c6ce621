"""`EnvConfig`: every knob of the training POMDP (`fieldbci.learning.env.FormationEnv`), with
its defaults; checkpoint headers and demonstration files record it field by field."""

from __future__ import annotations

from dataclasses import dataclass

from fieldbci.learning.obs import DEFAULT_OBS_KIND, OBS_KINDS

EXPERT_SOURCES: tuple[str, ...] = ("truth", "telemetry")
FAR_START_VERTICAL = 0.3
"""Vertical share of a recovery start's direction: far off in height would start near the ground."""


@dataclass(frozen=True)
class EnvConfig:
    """Configuration of `FormationEnv`. All randomisation is drawn from `seed`."""

    n_envs: int = 64
    """Number of independent environments E stepped together."""
    horizon_steps: int = 400
    """Fixed episode length in control steps (0.05 s each); no early termination."""
    seed: int = 0
    """Seed of every random draw (starts, noise, radio, gusts)."""
    random_start: bool = True
    """Start each episode at a uniformly random arc length of the spiral (else at s = 0)."""
    start_offslot_std_m: float = 1.0
    """Std of each follower's initial displacement from its slot (m, per axis)."""
    start_vel_std_mps: float = 0.5
    """Std of each follower's initial velocity (m/s, per axis); the master starts at rest."""
    far_start_fraction: float = 0.0
    """Fraction of followers that start far from their slot instead (recovery starts): in a
    random direction (vertical part scaled by `FAR_START_VERTICAL`), at a distance uniform in
    [0, `far_start_max_m`]. Without them an episode almost never shows a follower tens of metres
    off its slot with a stale broadcast, which is where a field trial loses one."""
    far_start_max_m: float = 25.0
    """Largest distance of a recovery start from its slot (m)."""
    blackout_rate_hz: float = 0.0
    """Per link, the rate at which a blackout starts (1/s): the follower then hears nothing for
    a time uniform in [1, `blackout_max_s`] s, on top of the mission's radio. A field link drops
    for seconds now and then; the missions' burst model rarely gives a training episode one long
    enough, so a policy never learns to fly on its prediction through it."""
    blackout_max_s: float = 6.0
    """Longest blackout (s)."""
    start_blackout_fraction: float = 0.0
    """Fraction of followers whose link goes deaf right after the first broadcast it delivers in
    an episode, for a time uniform in [1, `blackout_max_s`] s. Every episode starts with the
    master at rest and leaving, as a mission's go after the hold: a follower that hears the hold
    and then nothing for 4 s (spiral_8 family seed 9001 mission 001, `up`) must fly the plan's
    predicted ramp, which the blackouts of `blackout_rate_hz` show too rarely at the go and too
    often everywhere else (where the master's real hover times leave the plan's)."""
    expert_source: str = "truth"
    """What the demonstrating expert flies by: `truth` (the world's positions) or `telemetry`
    (the master's and the follower's own position estimates, as `expert-telemetry` in the
    runners). A follower never sees truth, so imitating a truth expert from noisy inputs learns
    its gain shrunk by the noise (the regression-dilution of BC); the telemetry expert's labels
    carry the same estimation errors as the observation."""
    gust_std_max_mps: float = 0.5
    """Per episode, gust std ~ U(0, this) is added to the mission's `gust_std_mps`."""
    gust_tau_s: float = 2.0
    """Correlation time of the gust process (s)."""
    gust_coupling_per_s: float = 0.5
    """How strongly a gust velocity accelerates a vehicle the controller flies (1/s)."""
    extra_loss_prob: float = 0.0
    """A further independent drop probability per broadcast, on top of the mission's
    `radio.extra_loss`: the channel runs with extra_loss = 1 - (1 - mission) (1 - this).
    To evaluate a policy on JSBSim under the link it trained on, put that figure in the
    mission's `radio.extra_loss` instead (and leave this at 0)."""
    vel_tau_s: float = 0.2
    """Time constant of the closed-loop velocity response (s). The defaults of this and the
    next three fields are fitted to JSBSim's F450 under `fieldbci.dynamics.FlightController`
    (`fieldbci bench learning --gap`)."""
    accel_tau_s: float = 0.1
    """Lag of the achieved acceleration behind the desired one (attitude loop, s)."""
    max_accel_xy_mps2: float = 7.0
    """Horizontal acceleration limit (m/s^2): about g tan(35 deg), the controller's tilt limit."""
    max_accel_z_mps2: float = 5.0
    """Vertical acceleration limit (m/s^2)."""
    yaw_tau_s: float = 0.3
    """Time constant of the master's heading response to the guidance yaw (s)."""
    max_yaw_rate_radps: float = 1.5
    """Yaw rate limit (rad/s)."""
    max_speed_mps: float = 12.0
    """Actions are clipped to this speed (vector norm, m/s)."""
    max_climb_mps: float = 3.0
    """Climb speed limit of the flight controller (m/s)."""
    max_descent_mps: float = 2.0
    """Descent speed limit of the flight controller (m/s)."""
    obs: str = DEFAULT_OBS_KIND
    """Observation layout (`fieldbci.learning.obs.OBS_KINDS`: `engineered`, `raw`, `plan`, `plan_cmd`)."""

    def __post_init__(self) -> None:
        if self.n_envs < 1 or self.horizon_steps < 1:
            raise ValueError("EnvConfig: n_envs and horizon_steps must be >= 1")
        if not 0.0 <= self.extra_loss_prob <= 1.0:
            raise ValueError("EnvConfig: extra_loss_prob must be in [0, 1]")
        if self.expert_source not in EXPERT_SOURCES:
            raise ValueError(f"EnvConfig: expert_source must be one of {', '.join(EXPERT_SOURCES)}, got {self.expert_source!r}")
        if not self.blackout_rate_hz >= 0.0 or not self.blackout_max_s >= 1.0:
            raise ValueError("EnvConfig: blackout_rate_hz must be >= 0 and blackout_max_s >= 1")
        if not 0.0 <= self.start_blackout_fraction <= 1.0:
            raise ValueError("EnvConfig: start_blackout_fraction must be in [0, 1]")
        if not 0.0 <= self.far_start_fraction <= 1.0 or not self.far_start_max_m >= 0.0:
            raise ValueError("EnvConfig: far_start_fraction must be in [0, 1] and far_start_max_m >= 0")
        if self.obs not in OBS_KINDS:
            raise ValueError(f"EnvConfig: obs must be one of {', '.join(OBS_KINDS)}, got {self.obs!r}")
