kind: scenario
name: monopile
description: A monopile with transition piece in 30 m of water, scour protection at its foot.
vehicle: ../vehicles/bluerov2_heavy.yaml
seed: 0
water: {density: 1025.0, depth: 30.0}
bounds: {min: [-12.0, -12.0, 14.0], max: [12.0, 12.0, 29.6]}
initial_pose: {position: [-10.0, 0.0, 20.0], rpy_deg: [0.0, 0.0, 0.0]}
structures:
  - type: monopile
    position: [0.0, 0.0, 30.0]
    pile_radius: 3.0
    transition_piece_radius: 3.4
    transition_piece_bottom_depth: 16.0
    top_depth: 0.0
    scour_protection_radius: 6.0
current: {type: constant, velocity: [0.2, 0.1, 0.0]}
sensors:
  depth_camera: {mount: {position: [0.2, 0.0, 0.05], rpy_deg: [0.0, -20.0, 0.0]}}
