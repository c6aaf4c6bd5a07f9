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
