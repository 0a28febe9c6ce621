# A tiny family for tests: 2-3 followers, a quarter turn, one short hover; fast to fly.
family: tiny_fam
swarm:
  followers: {min: 2, max: 3}
  slots: [left, right, back, back_left_down, back_right_up]
  slot_spacing_m: {min: 3.0, max: 3.5}
path:
  spiral:
    start_radius_m: {min: 20.0, max: 30.0}
    end_radius_m: {min: 20.0, max: 30.0}
    turns: {min: 0.15, max: 0.25}
    start_alt_m: {min: 10.0, max: 14.0}
    end_alt_m: {min: 10.0, max: 14.0}
    start_angle_deg: {min: 0.0, max: 360.0}
  cruise_speed_mps: {min: 6.0, max: 9.0}
  hover_points: {count: 1, hover_s: {min: 1.0, max: 2.0}}
  settle_timeout_s: 10.0
radio:
  broadcast_hz: {choice: [5.0, 10.0]}
  extra_loss: {min: 0.0, max: 0.1}
  loss_at_slot: {min: 0.1, max: 0.6}
sensors: {gps_noise_m: {min: 0.2, max: 0.4}}
environment:
  wind_speed_mps: {min: 0.0, max: 2.0}
  wind_from_deg: {min: 0.0, max: 360.0}
  gust_std_mps: {min: 0.0, max: 0.5}
