kind: scenario
name: hull
description: >-
  Hull inspection of a 30 m vessel (8 m beam, 4 m draft) at anchor in 20 m of water,
  from a mesh file; a tidal current sets along the hull.
vehicle: ../vehicles/bluerov2_heavy.yaml
seed: 0
water: {density: 1025.0, depth: 20.0}
bounds: {min: [-20.0, -10.0, 0.5], max: [20.0, 10.0, 10.0]}
initial_pose: {position: [-18.0, 0.0, 3.0], rpy_deg: [0.0, 0.0, 0.0]}
structures:
  - type: mesh
    name: hull
    # x forward (bow north), y starboard, z down, waterline at z = 0.
    file: ../meshes/hull.stl
    pose: {position: [0.0, 0.0, 0.0], rpy_deg: [0.0, 0.0, 0.0]}
current: {type: tidal, max_speed: 0.25, minor_axis_ratio: 0.1, direction_deg: 0.0, period: 44712.0, phase_deg: 90.0}
sensors:
  depth_camera: {rate: 5.0, width: 160, height: 120, horizontal_fov_deg: 80.0, max_range: 10.0, mount: {position: [0.2, 0.0, 0.05], rpy_deg: [0.0, 20.0, 0.0]}}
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
