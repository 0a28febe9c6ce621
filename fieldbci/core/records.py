"""Frozen records passed between parts of the world. Units in the names, NED local frame."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VehicleState:
    """Ground truth of one vehicle at sim time `t_ns` (what `/uav{k}/truth` logs)."""

    t_ns: int
    pos_ned_m: tuple[float, float, float]
    vel_ned_mps: tuple[float, float, float]
    rpy_rad: tuple[float, float, float]  # roll, pitch, yaw (yaw in [-pi, pi))
    rates_frd_radps: tuple[float, float, float]
    motor_cmd: tuple[float, float, float, float]  # 0..1, JSBSim engine order FR, AL, FL, AR
    propulsion_power_w: float
    on_ground: bool


@dataclass(frozen=True)
class VelocitySetpoint:
    """Offboard velocity command in NED with an optional yaw (rad, NED heading)."""

    t_ns: int
    vel_ned_mps: tuple[float, float, float]
    yaw_rad: float | None = None
