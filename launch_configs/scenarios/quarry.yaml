kind: scenario
name: quarry
description: >-
  A rough rock face in a flooded fresh-water quarry, 20 m deep; the face looks south
  and rises to the surface.
vehicle: ../vehicles/bluerov2_heavy.yaml
seed: 0
water: {density: 1000.0, depth: 20.0}
# The face's mean plane is x = 0 (relief within about +-1.3 m); its ends and the rock
# behind it lie outside the bounds.
bounds: {min: [-12.0, -11.0, 1.0], max: [1.5, 11.0, 19.6]}
initial_pose: {position: [-8.0, 0.0, 8.0], rpy_deg: [0.0, 0.0, 0.0]}
structures:
  - type: quarry_face
    position: [0.0, 0.0, 20.0]
    yaw_deg: 180.0
    width: 25.0
    height: 20.0
    roughness: 0.4
    seed: 3
current: {type: constant, velocity: [0.0, 0.0, 0.0]}
sensors:
  depth_camera: {rate: 5.0, width: 160, height: 120, horizontal_fov_deg: 80.0, max_range: 10.0, mount: {position: [0.2, 0.0, 0.05], rpy_deg: [0.0, -15.0, 0.0]}}
