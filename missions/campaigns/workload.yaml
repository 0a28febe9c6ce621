# The paper's Fig. 6: each metric (energy above all) against the computation workload W_i in
# CPU cycles per bit, BCI, MAGAIL, ILPO and BC, 5 and 8 followers, 100 runs per point.
# Run from the repository root:
#   fieldbci campaign run missions/campaigns/workload.yaml --out campaigns/workload
#   fieldbci campaign report campaigns/workload --out docs/figures/workload
name: workload
runner: headless
runs: 100
seed: 2000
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
    compute.workload_cycles_per_bit: [500, 1000, 1500, 2000, 2500]
