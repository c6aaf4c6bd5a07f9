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
  dvl: {rate: 5.0, beam_angle_deg: 22.5, max_range: 50.0}   # a Water Linked A50 class DVL
# How the vehicle the simulator flies differs from the vehicle file the stack uses
# (merrow.sim.truth): `mismatch: perturbed` draws it per run seed from the spreads below;
# `none` flies the file exactly (its thruster lag included).
truth:
  mismatch: perturbed
  distribution: uniform
  mass: 0.03                    # relative spread (mass and inertia; net buoyancy apart)
  added_mass: 0.3
  linear_damping: 0.3
  quadratic_damping: 0.3
  center_of_buoyancy: 0.005     # m per axis
  buoyancy_offset: 0.01         # fraction of the weight
  thruster_lag_spread: 0.3     # relative, around the vehicle file's thruster_lag
  thruster_deadband: 0.3        # N
  thrust_gain: 0.1              # forward and reverse gains drawn apart
  tether: null                  # e.g. {anchor: [-20.0, 0.0, 0.0], tension: 2.0, drag_per_metre: 2.5}
