# Held-out suite of launch_configs/tuning/bluerov2_pd.yaml: other structures, currents
# and drawn vehicles than its training suite; never searched on.
kind: suite
name: tuning_pd_heldout
description: The hull and the gravity base with the PD controller, other seeds and currents.

defaults:
  controller: pd
  estimator: truth
  vehicle: perturbed
  settle_time: 6.0

cases:
  - name: hull_port_side
    scenario: scenarios/hull.yaml
    goals: [[-6.0, -7.0, 3.0, 90.0]]
    current: {type: constant, velocity: [0.1, 0.1, 0.0]}
    seeds: [11]

  - name: gravity_base_side
    scenario: scenarios/gravity_base.yaml
    goals: [[0.0, -8.0, 32.0, 90.0]]
    current: {type: constant, velocity: [0.3, 0.0, 0.0]}
    seeds: [12]
