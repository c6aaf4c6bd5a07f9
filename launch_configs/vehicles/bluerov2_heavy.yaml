kind: vehicle
name: BlueROV2 Heavy
source: >-
  von Benzon, Sorensen, Uth, Ouerghi, Pedersen, Jacobsen, "An open-source benchmark
  simulator: control of a BlueROV2 underwater robot", J. Mar. Sci. Eng. 2022 (mass,
  volume, CB, inertia, added mass, damping); thruster layout of the Blue Robotics heavy
  configuration; T200 thrust at 16 V rounded down (about 40 N forward, 30 N reverse).
estimated: false
mass: 13.5                      # kg
displaced_volume: 0.0134        # m^3
center_of_gravity: [0.0, 0.0, 0.0]
center_of_buoyancy: [0.0, 0.0, -0.01]   # 1 cm above CG (FRD, z down)
inertia: [0.26, 0.23, 0.37]     # kg m^2
added_mass: [6.36, 7.12, 18.68, 0.189, 0.135, 0.222]
linear_damping: [13.7, 0.0, 33.0, 0.0, 0.8, 0.0]
quadratic_damping: [141.0, 217.0, 190.0, 1.19, 0.47, 1.5]
size: [0.46, 0.58, 0.26]        # length, width, height (m)
thrusters:
  # Four horizontal thrusters at 45 degrees (vectored), four vertical.
  - {name: h_front_right, position: [0.156, 0.111, 0.085], direction: [0.7071, -0.7071, 0.0], max_forward: 40.0, max_reverse: 30.0}
  - {name: h_front_left, position: [0.156, -0.111, 0.085], direction: [0.7071, 0.7071, 0.0], max_forward: 40.0, max_reverse: 30.0}
  - {name: h_rear_right, position: [-0.156, 0.111, 0.085], direction: [0.7071, 0.7071, 0.0], max_forward: 40.0, max_reverse: 30.0}
  - {name: h_rear_left, position: [-0.156, -0.111, 0.085], direction: [0.7071, -0.7071, 0.0], max_forward: 40.0, max_reverse: 30.0}
  - {name: v_front_right, position: [0.12, 0.218, 0.0], direction: [0.0, 0.0, 1.0], max_forward: 40.0, max_reverse: 30.0}
  - {name: v_front_left, position: [0.12, -0.218, 0.0], direction: [0.0, 0.0, 1.0], max_forward: 40.0, max_reverse: 30.0}
  - {name: v_rear_right, position: [-0.12, 0.218, 0.0], direction: [0.0, 0.0, 1.0], max_forward: 40.0, max_reverse: 30.0}
  - {name: v_rear_left, position: [-0.12, -0.218, 0.0], direction: [0.0, 0.0, 1.0], max_forward: 40.0, max_reverse: 30.0}
thruster_lag: 0.08              # s, first-order; estimated: a T200 on its ESC settles in about a quarter second
limits:
  velocity: [0.6, 0.6, 0.4, 0.6]        # x, y, z (m/s), yaw (rad/s)
  acceleration: [0.3, 0.3, 0.2, 0.4]    # m/s^2, rad/s^2
  jerk: [0.6, 0.6, 0.4, 0.8]            # m/s^3, rad/s^3
# Tuning of the stack that flies this vehicle; every key is optional (defaults shown).
# mpc:                          # merrow.control.mpc.MPCSettings
#   horizon: 20                 # shooting intervals, 2..200
#   dt: 0.1                     # s; the MPC runs at 1/dt
#   position_weight: [200.0, 200.0, 200.0, 50.0]
#   velocity_weight: [10.0, 10.0, 10.0, 2.0]
#   terminal_factor: 5.0
#   thrust_weight: 1.0e-4
#   thrust_rate_weight: 2.0e-3
#   tilt_moment_weight: 100.0
#   tilt_gains: [20.0, 5.0]     # roll/pitch damper kp, kd
#   solver: rti                 # rti | ipopt
#   qp_solver: hpipm            # hpipm | qrqp
#   deadline: null              # s; set it on the vehicle (e.g. 0.05)
#   max_shifted_steps: 5
#   station_gains: [1.0, 2.0]
#   max_position_error: 2.0     # m
#   max_yaw_error: 1.0          # rad
#   compensate_current: true
#   jit: false
# pd:                           # merrow.control.pd.PdGains
#   kp: [12.0, 12.0, 20.0, 2.5]
#   kd: [24.0, 24.0, 30.0, 2.0]
#   kp_roll_pitch: 2.0
#   kd_roll_pitch: 0.5
#   feedforward: true
#   rate: 20.0                  # Hz
# The estimator's measurement noise is its tuning, set here from data-sheet class figures
# with a margin; it is never read from the sensors' messages (a simulator's own figures).
estimator:                      # merrow.estimation.ekf.EkfSettings; other keys as the defaults below
  pressure: {noise_std: [0.03]}                              # m
  ahrs: {noise_std: [0.0122, 0.0122, 0.0436]}                # rad: 0.7, 0.7, 2.5 deg
  visual_odometry: {noise_std: [0.004, 0.004, 0.004, 0.003, 0.003, 0.003]}  # m, rad per keyframe
  dvl: {noise_std: [0.015, 0.015, 0.008]}                    # m/s, body x, y, z
#   gyro_noise_density: 1.7e-4  # rad/s/sqrt(Hz)
#   accel_noise_density: 2.0e-3 # m/s^2/sqrt(Hz)
#   gyro_bias_random_walk: 2.0e-5
#   accel_bias_random_walk: 3.0e-4
#   velocity_noise_density: 2.0e-3
#   current_random_walk: 2.0e-3
#   use_model: true
#   model_accel_std: 0.1        # m/s^2
#   model_thrust_lag: null      # s: the thrusters' first-order lag the model update assumes
#                               # (null: this file's thruster_lag)
#   model_damping_uncertainty: 0.3  # relative error of this file's damping (a consider state)
#   model_force_uncertainty: 0.01   # unmodelled constant force, fraction of the weight (consider)
#   vo_timeout: 1.0             # s
#   gate_probability: 0.999
#   history_length: 1.0         # s
#   initial: {position: 0.05, attitude: 0.02, velocity: 0.05, gyro_bias: 1.0e-3, accel_bias: 2.0e-2, heading_bias: 0.01745}
