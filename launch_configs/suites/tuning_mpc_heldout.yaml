# Held-out suite of launch_configs/tuning/bluerov2_mpc.yaml: never searched on. Other
# structures, goals, currents (still water to 0.4 m/s) and drawn vehicles (seeds 11-13)
# than the training suite; the tuned weights and the vehicle file's own are compared here.
kind: suite
name: tuning_mpc_heldout
description: >-
  The hull, the gravity base, another monopile goal and another wall pattern, in still
  water and currents up to 0.4 m/s, with vehicles drawn from other seeds.

defaults:
  controller: mpc
  estimator: truth
  vehicle: perturbed
  settle_time: 6.0

cases:
  - name: hull_port_side
    scenario: scenarios/hull.yaml
    goals: [[-6.0, -7.0, 3.0, 90.0]]
    current: {type: constant, velocity: [0.0, 0.0, 0.0]}
    seeds: [11]

  - name: gravity_base_side
    scenario: scenarios/gravity_base.yaml
    goals: [[0.0, -8.0, 32.0, 90.0]]
    current: {type: constant, velocity: [0.25, 0.0, 0.0]}
    seeds: [12]

  - name: monopile_quarter
    scenario: scenarios/monopile.yaml
    goals: [[0.0, 10.0, 22.0, -90.0]]
    current: {type: constant, velocity: [0.4, 0.0, 0.0]}
    seeds: [13]

  - name: harbour_wall_ladder
    scenario: scenarios/harbour_wall.yaml
    start: [4.0, 3.0, 6.0, 180.0]
    waypoints:
      - [4.0, -3.0, 6.0, 180.0]
      - [3.0, -3.0, 4.0, 180.0]
      - [3.0, 3.0, 4.0, 180.0]
    current: {type: constant, velocity: [0.3, 0.05, 0.0]}
    seeds: [11, 12]
