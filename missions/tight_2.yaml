# A tight spiral for the fairness of the normalized reward: 18 m radius at 6 m/s (the
# formation turns at 0.33 rad/s), followers left and right of the master 4 m from it. A
# follower rigid with the master flies 1.33 m/s faster (outside) or slower (inside) than the
# master's command, more than the 1 m/s action tolerance: only the rigid-slot correct action
# (DESIGN "Metrics") scores such a follower as right. Short, for tests: half a turn, two
# brief hovers.
name: tight-2
swarm:
  followers: 2
  slot_spacing_m: 4.0
  formation: [left, right]
path:
  spiral:
    start_radius_m: 18.0
    end_radius_m: 18.0
    turns: 0.5
    start_alt_m: 15.0
    end_alt_m: 17.0
  cruise_speed_mps: 6.0
  hover_points:
    - {at: 0.5, hover_s: 1.0}
    - {at: 1.0, hover_s: 1.0}
  settle_timeout_s: 10.0
