# The regression suite over the shipped scenarios: `merrow validate` checks it, and each
# case flies the real stack (OMPL RRT* where goals are given, ruckig, the MPC, the EKF)
# in the closed-loop simulator. Every key is described in merrow.check.suite; the
# criteria and their built-in thresholds in merrow.check.criteria.
#
# Poses are [x, y, z, yaw_deg]: NED metres (z is depth), the heading in degrees.
kind: suite
name: regression
description: >-
  Plain flights on the harbour wall, monopile, hull and gravity base that must pass with
  the default thresholds, and cases that must fail with their reason (a goal inside a
  structure, a current beyond the vehicle's thrust, a goal in unknown space, and one
  planted failure per criterion).

defaults:
  controller: mpc          # pd | mpc
  estimator: ekf           # truth | ekf
  vehicle: nominal         # nominal | perturbed (drawn per seed from the scenario's truth:)
  map: surface             # surface | start_view | {file: MAP.bt}
  seeds: [0]               # one run per seed
  settle_time: 8.0         # s flown after the reference ends, holding its last pose
  criteria: {}             # thresholds by name over the built-in ones; null switches one off
                           # e.g. {tracking_rms: 0.15, saturation_fraction: null}

cases:
  # ---- must pass ----------------------------------------------------------------
  - name: monopile_far_side
    scenario: scenarios/monopile.yaml        # start: its initial pose [-10, 0, 20, 0]
    goals: [[10.0, 0.0, 20.0, 180.0]]         # around the pile to the far side, facing it

  - name: harbour_wall_box
    scenario: scenarios/harbour_wall.yaml
    start: [3.0, -2.0, 4.0, 180.0]            # 3 m off the wall, facing it
    waypoints:                                # a 4 m x 3 m box along the face, no planning
      - [3.0, 2.0, 4.0, 180.0]
      - [3.0, 2.0, 7.0, 180.0]
      - [3.0, -2.0, 7.0, 180.0]
      - [3.0, -2.0, 4.0, 180.0]

  - name: hull_port_side
    scenario: scenarios/hull.yaml
    goals: [[-6.0, -7.0, 3.0, 90.0]]          # from astern to the port side, facing the hull

  - name: gravity_base_side
    scenario: scenarios/gravity_base.yaml
    goals: [[0.0, -8.0, 32.0, 90.0]]          # a quarter round the shaft, facing it

  - name: hull_perturbed_vehicle
    scenario: scenarios/hull.yaml
    goals: [[-6.0, -7.0, 3.0, 90.0]]
    vehicle: perturbed                        # damping, added mass, thrusters drawn apart per seed
    seeds: [1, 2]

  - name: monopile_arc
    scenario: scenarios/monopile.yaml
    trajectory: monopile_arc.csv              # t,x,y,z,yaw (rad); starts at its first row
    settle_time: 5.0

  # ---- must fail, with their reason ----------------------------------------------
  - name: goal_inside_monopile
    scenario: scenarios/monopile.yaml
    goals: [[0.0, 0.0, 20.0, 0.0]]
    expect: {fail: "planning:goal_in_collision"}

  - name: goal_in_unknown_space
    scenario: scenarios/gravity_base.yaml
    map: start_view                           # only what the camera sees turning at the start
    goals: [[8.0, 0.0, 32.0, 180.0]]          # behind the shaft: never seen
    expect: {fail: "planning:goal_in_unknown"}

  - name: waypoint_into_wall
    scenario: scenarios/harbour_wall.yaml
    start: [3.0, 0.0, 4.0, 180.0]
    waypoints: [[0.3, 0.0, 4.0, 180.0]]       # inside the margin of the wall's face
    expect: {fail: "trajectory:in_collision"}

  - name: current_beyond_thrust
    scenario: scenarios/monopile.yaml
    goals: [[10.0, 0.0, 20.0, 180.0]]
    current: {type: constant, velocity: [0.0, 1.2, 0.0]}   # sideways, over the sway thrust
    settle_time: 5.0
    expect: {fail: tracking_max_error}

  - name: current_beyond_thrust_never_settles
    scenario: scenarios/harbour_wall.yaml
    start: [4.0, 0.0, 4.0, 180.0]
    goals: [[4.0, 0.0, 6.0, 180.0]]
    current: {type: constant, velocity: [0.0, 1.2, 0.0]}   # along the wall, over the sway thrust
    criteria: {tracking_max_error: null, tracking_rms: null}
    settle_time: 5.0
    expect: {fail: time_to_reach}

  - name: mpc_failures_in_strong_current
    scenario: scenarios/harbour_wall.yaml
    start: [4.0, 0.0, 4.0, 180.0]
    goals: [[4.0, 0.0, 6.0, 180.0]]
    current: {type: constant, velocity: [0.0, 1.6, 0.0]}   # the QP fails as the vehicle is swept off
    criteria: {tracking_max_error: null, tracking_rms: null, time_to_reach: null, saturation_fraction: null}
    settle_time: 5.0
    expect: {fail: mpc_failures}

  - name: current_pushes_onto_pile
    scenario: scenarios/monopile.yaml
    start: [-4.3, 0.0, 20.0, 0.0]             # 0.6 m of water between the box and the pile
    goals: [[-4.3, 0.0, 20.5, 0.0]]
    current: {type: constant, velocity: [1.2, 0.0, 0.0]}   # onto the pile, over the thrust
    settle_time: 5.0
    expect: {fail: collisions}

  - name: tight_clearance
    scenario: scenarios/hull.yaml
    goals: [[-6.0, -7.0, 3.0, 90.0]]
    criteria: {min_clearance: 5.0}            # planted: the goal is 3 m from the hull
    expect: {fail: min_clearance}

  - name: tight_tracking_rms
    scenario: scenarios/gravity_base.yaml
    goals: [[0.0, -8.0, 32.0, 90.0]]
    criteria: {tracking_rms: 0.01}            # planted: below what the MPC on the EKF reaches
    expect: {fail: tracking_rms}

  - name: tight_saturation
    scenario: scenarios/harbour_wall.yaml
    start: [3.0, -2.0, 4.0, 180.0]
    waypoints: [[3.0, 2.0, 4.0, 180.0], [3.0, -2.0, 4.0, 180.0]]
    criteria: {saturation_fraction: 0.0}      # planted: any tick at a thrust limit fails
    expect: {fail: saturation_fraction}

  - name: mpc_deadline_overrun
    scenario: scenarios/monopile.yaml
    goals: [[-10.0, 2.0, 20.0, 0.0]]
    set: [vehicle.mpc.deadline=1.0e-6]        # every solve overruns: station keeping only
    criteria: {tracking_max_error: null, tracking_rms: null, time_to_reach: null, saturation_fraction: null}
    settle_time: 2.0
    expect: {fail: mpc_overruns}

  - name: tight_ekf_error
    scenario: scenarios/monopile.yaml
    goals: [[-10.0, 3.0, 20.0, 0.0]]
    criteria: {ekf_position_error_max: 0.005}  # planted: below the EKF's error
    settle_time: 2.0
    expect: {fail: ekf_position_error_max}

  - name: overconfident_ekf
    scenario: scenarios/monopile.yaml
    goals: [[-10.0, 3.0, 20.0, 0.0]]
    set:                                      # the EKF told its VO and DVL are 10x better than they are
      - vehicle.estimator.visual_odometry.noise_std=[0.0004, 0.0004, 0.0004, 0.0003, 0.0003, 0.0003]
      - vehicle.estimator.dvl.noise_std=[0.0015, 0.0015, 0.0008]
      - vehicle.estimator.initial.position=0.005
    # it tracks worse too (0.57 m at most); the case judges the consistency check alone
    criteria: {tracking_max_error: null, tracking_rms: null, time_to_reach: null, ekf_position_error_max: null}
    settle_time: 2.0
    expect: {fail: ekf_nees_mean}
