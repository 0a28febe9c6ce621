# The learning bench's test family: 2 followers, a fifth of a turn, one short hover, a mild
# radio; about 45 s of sim time and 3 s of CPU per headless run.
family: pair_fam
swarm:
  followers: 2
  slots: [left, right, back]
  slot_spacing_m: {min: 3.0, max: 3.5}
path:
  spiral:
    start_radius_m: {min: 20.0, max: 25.0}
    end_radius_m: {min: 20.0, max: 25.0}
    turns: {min: 0.15, max: 0.2}
    start_alt_m: {min: 10.0, max: 12.0}
    end_alt_m: {min: 10.0, max: 12.0}
    start_angle_deg: {min: 0.0, max: 360.0}
  cruise_speed_mps: {min: 6.0, max: 8.0}
  hover_points: {count: 1, hover_s: {min: 1.0, max: 2.0}}
  settle_timeout_s: 10.0
radio:
  broadcast_hz: 10.0
  extra_loss: {min: 0.0, max: 0.1}
  loss_at_slot: {min: 0.1, max: 0.4}
sensors: {gps_noise_m: {min: 0.2, max: 0.3}}
environment:
  wind_speed_mps: {min: 0.0, max: 1.0}
  wind_from_deg: {min: 0.0, max: 360.0}
