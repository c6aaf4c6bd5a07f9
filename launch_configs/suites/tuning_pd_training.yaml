# Training suite of launch_configs/tuning/bluerov2_pd.yaml: the PD gains are searched on
# these. Drawn vehicles (the scenario's truth: spreads) on the true state, in currents.
kind: suite
name: tuning_pd_training
description: >-
  A goal around the monopile and a leg along the harbour wall with the PD controller,
  drawn vehicles, currents up to 0.25 m/s.

defaults:
  controller: pd
  estimator: truth
  vehicle: perturbed
  settle_time: 6.0

cases:
  - name: monopile_far_side
    scenario: scenarios/monopile.yaml
    goals: [[10.0, 0.0, 20.0, 180.0]]
    current: {type: constant, velocity: [0.0, 0.15, 0.0]}
    seeds: [1]

  - name: harbour_wall_leg
    scenario: scenarios/harbour_wall.yaml
    start: [3.0, -2.0, 4.0, 180.0]
    waypoints: [[3.0, 2.0, 4.0, 180.0], [3.0, 2.0, 6.0, 180.0]]
    current: {type: constant, velocity: [0.25, 0.0, 0.0]}
    seeds: [1, 2]
