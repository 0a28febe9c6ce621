# Issue 14's fault campaign: every fault kind on spiral_5 and spiral_8, 20 seeds each, with the
# plan-observation BCI policies (each flies only the swarm size it was trained for; see `policy:`).
# Each `faults` script is one kind, twice: in a hover (`at_hover`) and at a time (`at_s`, sim
# seconds after takeoff; on spiral_5 the cruise starts at ~20 s, hover 0 is ~35-45 s, hover 1
# from ~60 s, so at_s 28/50/52 fall in the cruise; spiral_8 assembles longer: cruise from ~27 s,
# hover 0 ~41-52 s, so there at_s 50 falls at the end of hover 0), on two different vehicles; vehicle_crash takes out a follower, then the master
# (expected: every follower holds, returns and lands). gps_loss also hits the `up` follower
# (1, above the master and `down`) in the last hover: it lands in place there and through the
# return (the case session 5 saw at 0.66 m). swarm.link_timeout_s turns on the
# followers' own reaction to a silent link (fly to the flight plan's slot, rejoin).
# Run from the repository root (headless, resumable):
#   nice -n 10 fieldbci campaign run missions/campaigns/faults.yaml --out campaigns/faults --workers 1
#   fieldbci campaign faults campaigns/faults          # the per-fault table (docs/results.md)
name: faults
runner: headless
runs: 20
seed: 14000
timeout_s: 1800
grid:
  mission: [missions/spiral_5.yaml, missions/spiral_8.yaml]
  # The figures of docs/results.md (sessions 8-10) were flown with session 5's bci_5 and bci_8,
  # kept as previous/bci_{5,8}_plan.pt so that a rerun reproduces them (up to session 15's link
  # fallback change, docs/faults.md); the shipped bci_5.pt (session 15) and bci_8.pt (session 11)
  # have not flown this campaign yet.
  policy: [missions/policies/previous/bci_5_plan.pt, missions/policies/previous/bci_8_plan.pt]
  vary:
    swarm.link_timeout_s: [2.0]
    faults:
      - - {kind: gps_loss, vehicle: 2, at_hover: 0, duration_s: 10.0}
        - {kind: gps_loss, vehicle: 4, at_s: 52.0, duration_s: 10.0}
        - {kind: gps_loss, vehicle: 1, at_hover: 3}
      - - {kind: gps_glitch, vehicle: 1, at_hover: 1, duration_s: 3.0, offset_ned_m: [0.0, 2.0, 0.0]}
        - {kind: gps_glitch, vehicle: 3, at_s: 50.0, duration_s: 3.0, offset_ned_m: [2.0, 0.0, 0.0]}
      - - {kind: motor_failure, vehicle: 4, at_hover: 1, motor: 2, thrust_fraction: 0.0}
        - {kind: motor_failure, vehicle: 5, at_s: 28.0, motor: 1, thrust_fraction: 0.3}
      - - {kind: radio_blackout, vehicle: 1, at_hover: 0, duration_s: 5.0}
        - {kind: radio_blackout, vehicle: 5, at_s: 50.0, duration_s: 5.0}
      - - {kind: gcs_link_loss, vehicle: 3, at_hover: 0, duration_s: 15.0}
        - {kind: gcs_link_loss, vehicle: 5, at_s: 50.0}
      - - {kind: battery_drop, vehicle: 2, at_hover: 1, remaining: 0.05}
        - {kind: battery_drop, vehicle: 4, at_s: 50.0, remaining: 0.06}
      - - {kind: vehicle_crash, vehicle: 5, at_s: 50.0}
        - {kind: vehicle_crash, vehicle: 0, at_hover: 2}
      - - {kind: wind_gust, at_hover: 0, duration_s: 3.0, vector_ned_mps: [0.0, 6.0, 0.0]}
        - {kind: wind_gust, at_s: 50.0, duration_s: 4.0, vector_ned_mps: [4.0, 0.0, 0.0]}
