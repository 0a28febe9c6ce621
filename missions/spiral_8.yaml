# The paper's set-up with 8 followers: a rising spiral flown at 9 m/s with hover points,
# followers up/down, left/right, back, and three behind on the cube-corner diagonals
# (back-left-down, back-right-down, back-left-up), every one 3 m from the master and >= 2.76 m
# from each other. The square diagonals (back_left: 4.2 m from the master) lose half the
# broadcasts and, in every speed ramp, the link: no policy held them (measured, see README).
# The spiral starts at 30 m radius: at 9 m/s the formation turns at 0.3 rad/s, so a follower
# 3 m to the side flies within 0.9 m/s of the master's speed (inside the 1 m/s action tolerance).
name: spiral-8
home: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}
swarm:
  followers: 8
  slot_spacing_m: 3.0
  formation: [up, down, left, right, back, back_left_down, back_right_down, back_left_up]
  min_separation_m: 1.5
  compute: {master: tx2, followers: [nano, tx2, nano, tx2, nano, tx2, nano, tx2]}
path:
  spiral:
    center_ned_m: [0.0, 0.0]
    start_radius_m: 30.0
    end_radius_m: 50.0
    turns: 1.25
    start_alt_m: 20.0
    end_alt_m: 30.0
  cruise_speed_mps: 9.0
  # Gentle speed ramps into and out of the hover points: a follower's velocity lags the
  # master's by ~0.25 s, so at 3 m/s^2 a back slot falls ~1 m further behind during every
  # ramp, where the radio loses half its packets at 4.2 m and 83% at 6 m (DESIGN radio).
  accel_mps2: 1.5
  hover_points:
    - {at: 0.25, hover_s: 10.0}
    - {at: 0.50, hover_s: 10.0}
    - {at: 0.75, hover_s: 10.0}
    - {at: 1.00, hover_s: 10.0}
  settle_tolerance_m: 1.0
  settle_timeout_s: 30.0
radio:
  tx_power_w: 0.1
  bandwidth_hz: 1.0e6
  path_loss_exponent: 2.5
  noise_w: 1.0e-13
  interference_w: 1.0e-3
  sinr_threshold_db: 3.0
  rayleigh_fading: true
  message_bits: 2048
  broadcast_hz: 10.0
compute:
  profiles: {tx2: {cpu_hz: 2.0e9}, nano: {cpu_hz: 1.4e9}}
  workload_cycles_per_bit: 1000.0
  sample_bits: 4096
  xi: 1.0e-28
sensors: {gps_noise_m: 0.3, vel_noise_mps: 0.1}
environment: {wind_ned_mps: [0.0, 0.0, 0.0], gust_std_mps: 0.0}
geofence: {max_radius_m: 150.0, max_alt_m: 80.0}
scoring: {action_tolerance_mps: 1.0, action_delay_s: 1.0}
