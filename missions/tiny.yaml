# A small, fast mission for tests: 3 followers, half a turn, one short hover.
name: tiny
swarm:
  followers: 3
  formation: [left, right, back]
path:
  spiral:
    start_radius_m: 30.0
    end_radius_m: 32.0
    turns: 0.25
    start_alt_m: 10.0
    end_alt_m: 12.0
  cruise_speed_mps: 9.0
  hover_points:
    - {at: 0.5, hover_s: 3.0}
    - {at: 1.0, hover_s: 2.0}
  settle_timeout_s: 10.0
