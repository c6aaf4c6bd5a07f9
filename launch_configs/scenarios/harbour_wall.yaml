kind: scenario
name: harbour_wall
description: >-
  A 30 m straight quay wall in 12 m of water, its face looking north; inspect the
  underwater face from 1 m below the surface down to the seabed, with a weak current
  running along the wall.
vehicle: ../vehicles/bluerov2_heavy.yaml
seed: 0
water: {density: 1025.0, depth: 12.0}
# The wall's face is the plane x = 0; the wall's ends (y = +-15) lie outside the bounds.
bounds: {min: [-0.5, -12.0, 1.0], max: [12.0, 12.0, 11.6]}
initial_pose: {position: [8.0, 0.0, 5.0], rpy_deg: [0.0, 0.0, 180.0]}
structures:
  - type: harbour_wall
    position: [0.0, 0.0, 12.0]
    yaw_deg: 0.0
    length: 30.0
    height: 12.0
    thickness: 2.0
current: {type: constant, velocity: [0.0, 0.15, 0.0]}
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
