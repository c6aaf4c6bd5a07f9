# Fully resolved mission config (merrow 0.1.0, commit ea8782887ccd): `merrow validate` or run it as it is.
kind: mission
name: gravity_base_inspection
scenario:
  vehicle:
    name: BlueROV2 Heavy
    source: 'von Benzon, Sorensen, Uth, Ouerghi, Pedersen, Jacobsen, "An open-source
      benchmark simulator: control of a BlueROV2 underwater robot", J. Mar. Sci. Eng.
      2022 (mass, volume, CB, inertia, added mass, damping); thruster layout of the
      Blue Robotics heavy configuration; T200 thrust at 16 V rounded down (about 40
      N forward, 30 N reverse).'
    estimated: false
    mass: 13.5
    displaced_volume: 0.0134
    center_of_gravity:
    - 0.0
    - 0.0
    - 0.0
    center_of_buoyancy:
    - 0.0
    - 0.0
    - -0.01
    inertia:
    - 0.26
    - 0.23
    - 0.37
    added_mass:
    - 6.36
    - 7.12
    - 18.68
    - 0.189
    - 0.135
    - 0.222
    linear_damping:
    - 13.7
    - 0.0
    - 33.0
    - 0.0
    - 0.8
    - 0.0
    quadratic_damping:
    - 141.0
    - 217.0
    - 190.0
    - 1.19
    - 0.47
    - 1.5
    size:
    - 0.46
    - 0.58
    - 0.26
    thrusters:
    - name: h_front_right
      position:
      - 0.156
      - 0.111
      - 0.085
      direction:
      - 0.7071067811865476
      - -0.7071067811865476
      - 0.0
      max_forward: 40.0
      max_reverse: 30.0
    - name: h_front_left
      position:
      - 0.156
      - -0.111
      - 0.085
      direction:
      - 0.7071067811865476
      - 0.7071067811865476
      - 0.0
      max_forward: 40.0
      max_reverse: 30.0
    - name: h_rear_right
      position:
      - -0.156
      - 0.111
      - 0.085
      direction:
      - 0.7071067811865476
      - 0.7071067811865476
      - 0.0
      max_forward: 40.0
      max_reverse: 30.0
    - name: h_rear_left
      position:
      - -0.156
      - -0.111
      - 0.085
      direction:
      - 0.7071067811865476
      - -0.7071067811865476
      - 0.0
      max_forward: 40.0
      max_reverse: 30.0
    - name: v_front_right
      position:
      - 0.12
      - 0.218
      - 0.0
      direction:
      - 0.0
      - 0.0
      - 1.0
      max_forward: 40.0
      max_reverse: 30.0
    - name: v_front_left
      position:
      - 0.12
      - -0.218
      - 0.0
      direction:
      - 0.0
      - 0.0
      - 1.0
      max_forward: 40.0
      max_reverse: 30.0
    - name: v_rear_right
      position:
      - -0.12
      - 0.218
      - 0.0
      direction:
      - 0.0
      - 0.0
      - 1.0
      max_forward: 40.0
      max_reverse: 30.0
    - name: v_rear_left
      position:
      - -0.12
      - -0.218
      - 0.0
      direction:
      - 0.0
      - 0.0
      - 1.0
      max_forward: 40.0
      max_reverse: 30.0
    thruster_lag: 0.08
    limits:
      velocity:
      - 0.6
      - 0.6
      - 0.4
      - 0.6
      acceleration:
      - 0.3
      - 0.3
      - 0.2
      - 0.4
      jerk:
      - 0.6
      - 0.6
      - 0.4
      - 0.8
    kind: vehicle
    mpc:
      horizon: 20
      dt: 0.1
      position_weight:
      - 200.0
      - 200.0
      - 200.0
      - 50.0
      velocity_weight:
      - 10.0
      - 10.0
      - 10.0
      - 2.0
      terminal_factor: 5.0
      thrust_weight: 0.0001
      thrust_rate_weight: 0.002
      tilt_moment_weight: 100.0
      tilt_gains:
      - 20.0
      - 5.0
      solver: rti
      qp_solver: hpipm
      deadline: null
      max_shifted_steps: 5
      station_gains:
      - 1.0
      - 2.0
      max_position_error: 2.0
      max_yaw_error: 1.0
      compensate_current: true
      jit: false
      jit_cache_dir: null
    pd:
      kp:
      - 12.0
      - 12.0
      - 20.0
      - 2.5
      kd:
      - 24.0
      - 24.0
      - 30.0
      - 2.0
      kp_roll_pitch: 2.0
      kd_roll_pitch: 0.5
      feedforward: true
      rate: 20.0
    estimator:
      gyro_noise_density: 0.00017
      accel_noise_density: 0.002
      gyro_bias_random_walk: 2.0e-05
      accel_bias_random_walk: 0.0003
      velocity_noise_density: 0.002
      current_random_walk: 0.002
      use_model: true
      model_accel_std: 0.1
      model_thrust_lag: null
      model_damping_uncertainty: 0.3
      model_force_uncertainty: 0.01
      model_iterations: 3
      model_rate: 20.0
      model_corrects:
      - current
      model_corrects_without_vo:
      - current
      - velocity
      vo_timeout: 1.0
      pressure:
        enabled: true
        components: null
        noise_scale: 1.0
        noise_std:
        - 0.03
      ahrs:
        enabled: true
        components: null
        noise_scale: 1.0
        noise_std:
        - 0.0122
        - 0.0122
        - 0.0436
      visual_odometry:
        enabled: true
        components: null
        noise_scale: 1.0
        noise_std:
        - 0.004
        - 0.004
        - 0.004
        - 0.003
        - 0.003
        - 0.003
      dvl:
        enabled: true
        components: null
        noise_scale: 1.0
        noise_std:
        - 0.015
        - 0.015
        - 0.008
      position_fix:
        enabled: true
        components: null
        noise_scale: 1.0
        noise_std: null
      gate_probability: 0.999
      history_length: 1.0
      max_imu_gap: 0.25
      keyframe_tolerance: 0.001
      initial:
        position: 0.05
        attitude: 0.02
        velocity: 0.05
        gyro_bias: 0.001
        accel_bias: 0.02
        current:
        - 0.3
        - 0.3
        - 0.05
        heading_bias: 0.017453292519943295
    provenance: null
  seed: 0
  water:
    density: 1025.0
    depth: 45.0
    seabed: true
    visibility: null
  bounds:
    min:
    - -15.0
    - -15.0
    - 27.0
    max:
    - 15.0
    - 15.0
    - 44.6
  initial_pose:
    position:
    - -8.0
    - 0.0
    - 32.0
    rpy_deg:
    - 0.0
    - 0.0
    - 0.0
  structures:
  - type: gravity_base
    name: gravity_base
    position:
    - 0.0
    - 0.0
    - 45.0
    slab_radius: 8.0
    slab_height: 2.0
    cone_base_radius: 6.0
    cone_top_radius: 2.5
    cone_height: 8.0
    shaft_radius: 2.5
    top_depth: 0.0
  current:
    type: tidal
    max_speed: 0.3
    minor_axis_ratio: 0.2
    direction_deg: 30.0
    period: 44712.0
    phase_deg: 90.0
  sensors:
    depth_camera:
      rate: 5.0
      width: 160
      height: 120
      horizontal_fov_deg: 80.0
      min_range: 0.3
      max_range: 10.0
      depth_noise_coeff: 0.002
      mount:
        position:
        - 0.2
        - 0.0
        - 0.05
        rpy_deg:
        - 0.0
        - -25.0
        - 0.0
      tilt:
        pitch_min_deg: -45.0
        pitch_max_deg: 45.0
        rate_deg_s: 30.0
    imu:
      rate: 100.0
      gyro_noise_density: 0.00017
      gyro_bias_random_walk: 2.0e-05
      gyro_bias_initial_std: 0.001
      accel_noise_density: 0.002
      accel_bias_random_walk: 0.0003
      accel_bias_initial_std: 0.02
    visual_odometry:
      rate: 5.0
      translation_noise: 0.005
      translation_noise_floor: 0.002
      rotation_noise: 0.002
      min_valid_fraction: 0.05
      min_distance: 0.4
      dropout_probability: 0.01
    pressure:
      rate: 10.0
      noise_std: 0.02
    ahrs:
      rate: 10.0
      roll_pitch_noise_deg: 0.5
      heading_noise_deg: 2.0
      heading_bias_deg: 1.0
    dvl:
      rate: 5.0
      beam_angle_deg: 22.5
      min_range: 0.05
      max_range: 50.0
      noise_std: 0.005
      noise_fraction: 0.005
      dropout_probability: 0.02
      min_beams: 3
    sensing: ideal
    stereo:
      rate: 5.0
      factor: 2
      baseline: 0.25
      depth_every: 1
      max_depth_std: 0.25
      render:
        visibility: 12.0
        backscatter: 0.35
        max_range: 30.0
        texture_scale: 0.8
        texture_octaves: 5
        texture_persistence: 0.8
        spot_scale: 0.25
        spot_cover: 0.3
        albedo_min: 0.05
        albedo_max: 0.95
        texture_seed: 0
        read_noise: 0.008
        shot_noise: 0.01
      sgbm:
        min_disparity: 0
        num_disparities: 64
        block_size: 7
        p1_per_pixel: 16
        p2_per_pixel: 128
        uniqueness_ratio: 10
        speckle_window: 100
        speckle_range: 2
        disp12_max_diff: 1
        pre_filter_cap: 31
        mode: sgbm_3way
        refine_iterations: 1
        refine_window: 11
        min_texture: 3.0
        texture_window: 11
        open_water_px: 16
        disparity_std: 0.3
        min_depth: 0.3
        max_depth: 15.0
      odometry:
        max_features: 300
        quality_level: 0.01
        min_feature_distance: 8.0
        feature_block_size: 5
        klt_window: 15
        klt_levels: 2
        forward_backward_px: 0.5
        stereo_row_px: 0.7
        sgbm_agreement_px: 1.0
        min_depth: 0.5
        max_depth: 12.0
        ransac_threshold_px: 1.5
        ransac_iterations: 200
        ransac_confidence: 0.999
        min_stereo_points: 20
        min_inliers: 15
        pixel_std: 0.1
        disparity_std: 0.15
        refine_iterations: 3
        max_translation: 1.0
        max_rotation_deg: 20.0
  simulation:
    dt: 0.01
  truth:
    mismatch: perturbed
    seed: null
    distribution: uniform
    mass: 0.03
    added_mass: 0.3
    linear_damping: 0.3
    quadratic_damping: 0.3
    center_of_buoyancy: 0.005
    buoyancy_offset: 0.01
    thruster_lag: null
    thruster_lag_spread: 0.3
    thruster_deadband: 0.3
    thrust_gain: 0.1
    tether: null
  name: gravity_base
  kind: scenario
  description: 'A gravity-base wind-turbine foundation in 45 m of water (as in the
    paper''s North Sea trial): base slab, cone and shaft; inspect from the seabed
    up to 27 m depth.'
time_limit: 1800.0
seed: 0
operator:
  type: none
  timeline: null
autonomy:
  timeout: 20.0
  start_autonomous: false
  select_grace: 5.0
  strategy: shared_autonomy
  cycle_period: 2.0
  suggestions_per_set: 3
  local_box:
  - 8.0
  - 8.0
  - 4.0
  local_samples: 350
  global_samples: 150
  global_distance: 10.0
  frontier_distance: 3.0
  min_frontier_seen: 3
  low_information_cycles: 4
  current_margin: 0.2
  utility:
    weights:
      frontier: 0.4
      occupied: 0.1
      distance_current: 0.2
      distance_visited: 0.15
      sensing_range: 0.15
    optimal_range: 3.0
    sensing_range: 10.0
    travel_scale: 15.0
    novelty_scale: 3.0
  sensor:
    columns: 10
    rows: 7
    max_range: 10.0
mapping:
  resolution: 0.2
  max_range: 10.0
  prob_hit: 0.7
  prob_miss: 0.4
  clamp_min: 0.1192
  clamp_max: 0.971
  occupancy_threshold: 0.5
  frontier:
    rule: surface
    behind_cos: 0.5
    front_cos: 0.5
    cluster_distance: null
    min_cluster_size: 3
    normal_radius: 1.0
  insert_every: 1
  pixel_stride: 2
  clearing_range: 5.0
motion:
  collision:
    margin: 0.5
    unknown: obstacle
    unknown_margin: 1.5
    unknown_clearance: 0.2
    swept_step: null
    swept_yaw_step: 0.1
  planner:
    planner: rrtstar
    time_budget: 60.0
    simplification_time: 20.0
    simplification_rounds: 3
    yaw_scale: 0.5
    clearance_weight: 0.0
    clearance_reference: 2.0
    range: 5.0
    goal_bias: 0.05
    stop_at_first_solution: false
    max_iterations: 3000
    iterations_after_solution: 300
    depth:
      min_depth: 1.0
      seabed_clearance: 1.0
      max_depth: null
    alternative_goal_step: 0.2
    alternative_goal_max_distance: 5.0
    seed: null
    start_escape_distance: 1.0
    face_travel_distance: 3.0
    try_direct: true
    planning_padding: 0.1
  replan:
    time_budget: null
    trajectory:
      blend: 1.0
      check_position_step: 0.05
      check_yaw_step: 0.05
      duplicate_tolerance: 1.0e-06
    brake_decelerations:
    - 1.0
    - 0.5
    - 0.25
    retreat_distances:
    - 0.5
    - 1.0
    - 2.0
  collision_update_period: 2.0
  goal_tolerance: 0.5
  heading_tolerance: 0.35
  arrival_timeout: 10.0
  arrival_retries: 1
  sigma_gain: 2.0
  margin_step: 0.05
  max_margin_growth: 1.0
  lookahead:
    enabled: true
    latency: 0.5
    min_speed: 0.1
    min_facing_piece: 0.3
    facing_tolerance: 0.35
  camera_aim:
    enabled: true
    look_ahead: 3.0
    min_distance: 0.5
    view_margin: 0.35
  monitor:
    enabled: true
    tracking_error_bound: 1.0
    replan_from_estimate: 0.3
    cooldown: 2.0
    history_spacing: 0.2
    history_length: 3.0
control:
  controller: mpc
  estimator: ekf
fleet: null
