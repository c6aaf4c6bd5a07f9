kind: scenario
name: gravity_base
description: >-
  A gravity-base wind-turbine foundation in 45 m of water (as in the paper's North
  Sea trial): base slab, cone and shaft; inspect from the seabed up to 27 m depth.
vehicle: ../vehicles/bluerov2_heavy.yaml
seed: 0
water: {density: 1025.0, depth: 45.0}
bounds: {min: [-15.0, -15.0, 27.0], max: [15.0, 15.0, 44.6]}
initial_pose: {position: [-8.0, 0.0, 32.0], rpy_deg: [0.0, 0.0, 0.0]}
structures:
  - type: gravity_base
    position: [0.0, 0.0, 45.0]
    slab_radius: 8.0
    slab_height: 2.0
    cone_base_radius: 6.0
    cone_top_radius: 2.5
    cone_height: 8.0
    shaft_radius: 2.5
    top_depth: 0.0
current: {type: tidal, max_speed: 0.3, minor_axis_ratio: 0.2, direction_deg: 30.0, period: 44712.0, phase_deg: 90.0}
sensors:
  depth_camera: {rate: 5.0, width: 160, height: 120, horizontal_fov_deg: 80.0, max_range: 10.0, mount: {position: [0.2, 0.0, 0.05], rpy_deg: [0.0, -25.0, 0.0]}}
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
