kind: scenario
name: small_pile
description: >-
  A 1 m pile with a transition piece in 12 m of water: a quick mission (a few minutes
  of simulated time) for trying settings and for the test suite.
vehicle: ../vehicles/bluerov2_heavy.yaml
water: {density: 1025.0, depth: 12.0}
bounds: {min: [-6.0, -6.0, 5.0], max: [6.0, 6.0, 11.6]}
initial_pose: {position: [-4.0, 0.0, 8.5], rpy_deg: [0.0, 0.0, 0.0]}
structures:
  - {type: monopile, position: [0.0, 0.0, 12.0], pile_radius: 1.0, transition_piece_radius: 1.2, transition_piece_bottom_depth: 7.0, top_depth: 6.0}
current: {type: constant, velocity: [0.1, 0.0, 0.0]}
sensors:
  depth_camera: {mount: {position: [0.2, 0.0, 0.05], rpy_deg: [0.0, -20.0, 0.0]}}
