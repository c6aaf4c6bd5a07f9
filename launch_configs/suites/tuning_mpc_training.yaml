# Training suite of launch_configs/tuning/bluerov2_mpc.yaml: what the MPC's weights are
# searched on. A vehicle drawn apart from the vehicle file per seed (damping, added mass,
# thrusters: the scenario's truth: spreads) flies in currents of 0.1-0.3 m/s. The
# controller is given the true state (estimator: truth), as on a test day with external
# positioning: with the EKF, its drift of about 1 % of the distance flown is most of the
# tracking error, and no controller weight changes it.
kind: suite
name: tuning_mpc_training
description: >-
  A goal around the monopile and a box along the harbour wall, in side, diagonal and
  onshore currents up to 0.28 m/s, one drawn vehicle per case.

defaults:
  controller: mpc
  estimator: truth
  vehicle: perturbed
  settle_time: 6.0

cases:
  - name: monopile_far_side
    scenario: scenarios/monopile.yaml
    goals: [[10.0, 0.0, 20.0, 180.0]]
    current: {type: constant, velocity: [0.0, 0.1, 0.0]}     # across the path at the start
    seeds: [1]

  - name: monopile_far_side_diagonal_current
    scenario: scenarios/monopile.yaml
    goals: [[10.0, 0.0, 20.0, 180.0]]
    current: {type: constant, velocity: [0.2, 0.2, 0.0]}
    seeds: [2]

  - name: harbour_wall_box
    scenario: scenarios/harbour_wall.yaml
    start: [3.0, -2.0, 4.0, 180.0]
    waypoints:
      - [3.0, 2.0, 4.0, 180.0]
      - [3.0, 2.0, 7.0, 180.0]
      - [3.0, -2.0, 7.0, 180.0]
    current: {type: constant, velocity: [0.25, 0.1, 0.0]}   # onto the wall, and along it
    seeds: [3, 4]
