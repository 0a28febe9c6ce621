# Spiral missions with 8 followers, around the shipped spiral_8.yaml and well beyond it:
# tight turns (radius down to 15 m), climbing and descending, 5-10 m/s, any slot of the
# DESIGN set (square diagonals and cube corners included), 1-6 hover points, wind up to
# 4 m/s from any direction, gusts up to 1 m/s, and a radio that loses 10-60 % of the
# master's broadcasts at every slot's distance. Syntax: docs/families.md.
family: spiral_8
description: spiral missions, 8 followers, ranges around and beyond missions/spiral_8.yaml
swarm:
  followers: 8
  slots: [up, down, left, right, back, back_left, back_right, back_up, back_down, front_left,
          front_right, back_left_down, back_right_down, back_left_up, back_right_up]
  slot_spacing_m: {min: 3.0, max: 4.0}
  min_separation_m: 1.5
  # How the swarm is flown, copied into every mission (not drawn): a follower that hears no
  # broadcast for 2 s flies to its slot by the flight plan until broadcasts return (docs/faults.md).
  link_timeout_s: 2.0
  # ...and every follower command keeps it able to stop 2 m from each other vehicle (PX4-style
  # collision prevention on the ground station's estimates; docs/collision.md).
  collision_prevention_m: 2.0
path:
  spiral:
    center_ned_m: [0.0, 0.0]
    start_radius_m: {min: 15.0, max: 50.0}
    end_radius_m: {min: 15.0, max: 50.0}
    turns: {min: 0.5, max: 2.0}
    start_alt_m: {min: 12.0, max: 35.0}    # start and end drawn independently:
    end_alt_m: {min: 12.0, max: 35.0}      # climbing and descending spirals
    start_angle_deg: {min: 0.0, max: 360.0}
  cruise_speed_mps: {min: 5.0, max: 10.0}
  accel_mps2: 1.5                          # as the shipped missions (ramps into hovers)
  hover_points:
    count: {min: 1, max: 6}
    placement: {choice: [even, random]}
    hover_s: {min: 3.0, max: 10.0}
    min_gap: 0.05
    last_at_end: true
  settle_tolerance_m: 1.0
  settle_timeout_s: 30.0
radio:
  tx_power_w: {min: 0.05, max: 0.2, log: true}
  path_loss_exponent: {min: 2.2, max: 2.8}
  interference_w: {min: 2.0e-4, max: 2.0e-3, log: true}
  broadcast_hz: {min: 5.0, max: 10.0}
  extra_loss: {min: 0.0, max: 0.1}
  burst: {good_to_bad_hz: {min: 0.0, max: 0.3}, bad_to_good_hz: {min: 0.5, max: 2.0},
          bad_loss: {min: 0.5, max: 1.0}}
  latency_s: {min: 0.0, max: 0.05}
  jitter_s: {min: 0.0, max: 0.02}
  loss_at_slot: {min: 0.10, max: 0.60}    # combined loss at every slot's distance (redraw outside)
sensors:
  gps_noise_m: {min: 0.2, max: 0.5}
  vel_noise_mps: 0.1
environment:
  wind_speed_mps: {min: 0.0, max: 4.0}
  wind_from_deg: {min: 0.0, max: 360.0}
  gust_std_mps: {min: 0.0, max: 1.0}
geofence: {max_radius_m: 150.0, max_alt_m: 80.0}
scoring: {action_tolerance_mps: 1.0, action_delay_s: 1.0}
