kind: scenario
name: test_tank
description: >-
  A 12 m x 8 m x 4 m fresh-water test tank (walls and floor, no seabed), still water;
  for trials close to the walls.
vehicle: ../vehicles/bluerov2_heavy.yaml
seed: 0
water: {density: 1000.0, depth: 4.0, seabed: false}
# The inner faces of the walls and the floor lie on the bounds; the rim is above them.
bounds: {min: [-6.0, -4.0, 0.3], max: [6.0, 4.0, 4.0]}
initial_pose: {position: [-4.0, 0.0, 1.5], rpy_deg: [0.0, 0.0, 0.0]}
structures:
  - type: test_tank
    position: [0.0, 0.0, 4.0]
    size: [12.0, 8.0, 4.0]
    wall_thickness: 0.3
current: {type: constant, velocity: [0.0, 0.0, 0.0]}
sensors:
  depth_camera: {rate: 5.0, width: 160, height: 120, horizontal_fov_deg: 80.0, max_range: 6.0, mount: {position: [0.2, 0.0, 0.05], rpy_deg: [0.0, -20.0, 0.0]}}
  dvl: null                     # the tank has no seabed for bottom lock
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
