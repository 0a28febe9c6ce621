# The paper's Figs. 4-5: each metric against the number of hover points (1-4), BCI, MAGAIL,
# ILPO and BC, 5 and 8 followers, 100 independent runs per point (run k uses seed + k).
# Each checkpoint flies only the swarm size it was trained for (the others are skipped).
# Run from the repository root:
#   fieldbci campaign run missions/campaigns/hover_points.yaml --out campaigns/hover_points
#   fieldbci campaign report campaigns/hover_points --out docs/figures/hover_points
name: hover-points
runner: headless
runs: 100
seed: 1000
timeout_s: 1800
grid:
  mission: [missions/spiral_5.yaml, missions/spiral_8.yaml]
  policy:
    - missions/policies/bci_spiral5.pt
    - missions/policies/magail_spiral5.pt
    - missions/policies/ilpo_spiral5.pt
    - missions/policies/bc_spiral5.pt
    - missions/policies/bci_spiral8.pt
    - missions/policies/magail_spiral8.pt
    - missions/policies/ilpo_spiral8.pt
    - missions/policies/bc_spiral8.pt
  vary:
    # 1 to 4 hover points, evenly spaced along the spiral and ending at its end (as the
    # shipped missions), 10 s each.
    path.hover_points:
      - [{at: 1.0, hover_s: 10.0}]
      - [{at: 0.5, hover_s: 10.0}, {at: 1.0, hover_s: 10.0}]
      - [{at: 0.3333, hover_s: 10.0}, {at: 0.6667, hover_s: 10.0}, {at: 1.0, hover_s: 10.0}]
      - [{at: 0.25, hover_s: 10.0}, {at: 0.5, hover_s: 10.0}, {at: 0.75, hover_s: 10.0}, {at: 1.0, hover_s: 10.0}]
