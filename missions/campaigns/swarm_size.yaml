# The four algorithms at the paper's two swarm sizes (5 and 8 followers) on the shipped
# missions as they are (4 hover points), 100 runs per cell, with the expert on the same
# noisy GPS (expert-telemetry) as the reference a learned policy should reach.
# Run from the repository root:
#   fieldbci campaign run missions/campaigns/swarm_size.yaml --out campaigns/swarm_size
#   fieldbci campaign report campaigns/swarm_size --out docs/figures/swarm_size
name: swarm-size
runner: headless
runs: 100
seed: 3000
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
    - expert-telemetry
