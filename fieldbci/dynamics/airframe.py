"""The F450's parameters, shared by the flight controller and the surrogate.

Mass, inertia and geometry come from the wheel's `aircraft/F450` files. The motor tables
were measured on JSBSim 1.3.3 with the vehicle held down (`forces/hold-down`), each throttle
held 3 s (static thrust, advance ratio 0): thrust is 1.3588e-7 N/rpm^2 to four digits at
every point, and rotor speed follows the throttle through the brushless-motor model with a
time constant of about 0.053 s (measured from a 0.3 -> 0.5 step).
"""

from __future__ import annotations

import numpy as np

G_MPS2 = 9.80665
MASS_KG = 1.4
INERTIA_KGM2 = np.array([0.019, 0.019, 0.0252])  # Ixx, Iyy, Izz (FRD)
ARM_M = 0.1651  # |x| = |y| of each rotor from the CG
YAW_TORQUE_PER_THRUST_M = 0.0196  # N m of yaw reaction per N of thrust

# Engine order FR, AL, FL, AR; rotor positions (forward, right) in m and yaw sign: FR and AL
# spin so that their reaction torque yaws the body positive (nose right).
ROTOR_XY_M = np.array([[ARM_M, ARM_M], [-ARM_M, -ARM_M], [ARM_M, -ARM_M], [-ARM_M, ARM_M]])
ROTOR_YAW_SIGN = np.array([1.0, 1.0, -1.0, -1.0])

# Static thrust (N) and rotor speed (rpm) per motor at throttle 0, 0.05, ..., 1.0.
THROTTLE_TABLE = np.linspace(0.0, 1.0, 21)
STATIC_THRUST_N = np.array([
    0.0, 0.0555, 0.2306, 0.5127, 0.891, 1.3565, 1.9016, 2.5195, 3.2045, 3.9516, 4.7564,
    5.6148, 6.5234, 7.4791, 8.479, 9.5206, 10.6015, 11.7197, 12.8732, 14.0602, 15.2792,
])
STATIC_RPM = np.array([
    0.0, 639.4, 1302.8, 1942.4, 2560.7, 3159.7, 3741.0, 4306.1, 4856.4, 5392.9, 5916.6,
    6428.4, 6929.0, 7419.2, 7899.6, 8370.8, 8833.2, 9287.3, 9733.6, 10172.5, 10604.3,
])
THRUST_PER_RPM2 = 1.3588e-7
MAX_THRUST_N = float(STATIC_THRUST_N[-1])
HOVER_THRUST_N = MASS_KG * G_MPS2 / 4.0

# Drag: CD 1.0 on 0.0161 m^2 (Aero.xml), sea-level-ish density.
DRAG_CDA_M2 = 0.0161
AIR_DENSITY_KGM3 = 1.17  # ISA at 488 m + 20..30 m


def throttle_for_thrust(thrust_n: np.ndarray) -> np.ndarray:
    """Invert the static thrust table: throttle (0..1) that gives `thrust_n` per motor."""
    return np.interp(thrust_n, STATIC_THRUST_N, THROTTLE_TABLE)


def thrust_for_throttle(throttle: np.ndarray) -> np.ndarray:
    return np.interp(throttle, THROTTLE_TABLE, STATIC_THRUST_N)

# Rotor speed dynamics of JSBSim's brushless motor + propeller, identified on the held-down
# vehicle from 150 random throttle steps (least squares; residual 5e-11 rev/s^2, i.e. exact):
#   dn/dt = A u - B n - C - D (C_P(J) / C_P(0)) (rho / rho0) n^2      (n in rev/s)
# where u is the throttle commanded one frame earlier (JSBSim's actuators lag one frame).
ROTOR_A_RPS2 = 3272.41378
ROTOR_B_PER_S = 13.9798948
ROTOR_C_RPS2 = 11.7766634
ROTOR_D_PER_REV = 0.0252860785
RHO0_KGM3 = 1.168626  # density where it was identified (ISA at 488 m)
PROP_DIAMETER_M = 9.4 * 0.0254
G_LOCAL_MPS2 = 9.80674  # JSBSim's gravity at the default home (the IMU's reading at rest)


def isa_density_kgm3(alt_msl_m: np.ndarray | float) -> np.ndarray:
    """ISA troposphere density (kg/m^3) at an altitude above mean sea level."""
    return np.asarray(1.225 * (1.0 - 2.25577e-5 * np.asarray(alt_msl_m)) ** 4.2559)
