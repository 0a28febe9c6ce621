"""The world's fixed rates. Physics at 400 Hz (JSBSim's ground contact is unstable at 150 Hz
and below); guidance, policies and offboard setpoints at 20 Hz (PX4 offboard practice)."""

from __future__ import annotations

from fieldbci.core.units import NS_PER_S

PHYSICS_HZ = 400
PHYSICS_DT_NS = NS_PER_S // PHYSICS_HZ  # 2_500_000
CONTROL_HZ = 20
CONTROL_DT_NS = NS_PER_S // CONTROL_HZ  # 50_000_000
SUBSTEPS_PER_CONTROL = PHYSICS_HZ // CONTROL_HZ  # 20
TRUTH_LOG_HZ = 50  # /uav{k}/truth in the flight logs (headless and SITL alike)
TRUTH_LOG_DT_NS = NS_PER_S // TRUTH_LOG_HZ  # 20_000_000
GPS_FIX_HZ = 5.0  # GPS_RAW_INT rate of the shim vehicles (sim time), as a u-blox M8 at 5 Hz
# Sim time per wall time a world may be asked for (fly, sitl, bench, campaigns): an upper bound in lockstep.
MIN_SPEED, MAX_SPEED = 0.1, 20.0
GPS_AVG_FIXES = 5  # raw fixes a ground station averages before trusting a distance (1 s)
