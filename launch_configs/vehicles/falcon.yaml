kind: vehicle
name: Saab Seaeye Falcon (estimated)
source: >-
  ESTIMATED. No hydrodynamic parameter set of the Falcon is published. Dimensions
  (1.0 x 0.6 x 0.5 m), mass in air (about 60 kg), and bollard thrust (about 50 kgf
  forward, 35 kgf lateral, 13 kgf vertical, from 4 vectored horizontal and 1 vertical
  thruster) follow the manufacturer's data sheet. Everything else is scaled from the
  BlueROV2 Heavy (von Benzon 2022): added mass as a fraction of displaced mass per
  axis (surge 0.5, sway 0.55, heave 1.4 of the BlueROV2's ratios), inertia of a
  uniform box of the same mass, damping scaled by frontal area (linear) and by area
  times drag coefficient 1.0 (quadratic). Slightly positively buoyant (about 1 kg) as
  work-class vehicles are trimmed. Treat tracking and current figures as indicative.
estimated: true
mass: 60.0
displaced_volume: 0.0595              # 61 kg of sea water: about 1 kg positive
center_of_gravity: [0.0, 0.0, 0.0]
center_of_buoyancy: [0.0, 0.0, -0.08] # 8 cm above CG: strong passive roll/pitch stability
inertia: [3.1, 6.2, 6.8]              # box 1.0 x 0.6 x 0.5 m, 60 kg
added_mass: [28.0, 52.0, 85.0, 1.6, 3.4, 3.0]
linear_damping: [45.0, 60.0, 85.0, 4.0, 6.0, 5.0]
quadratic_damping: [160.0, 290.0, 360.0, 8.0, 12.0, 10.0]
size: [1.0, 0.6, 0.5]
thrusters:
  # Four vectored horizontal thrusters at 45 degrees in the plane of the CG (no pitch coupling;
  # roll and pitch are left to passive stability, as on the real vehicle) (about 125 N forward each,
  # giving about 490 N surge / 350 N sway after losses), one vertical (about 130 N).
  - {name: h_front_right, position: [0.35, 0.22, 0.0], direction: [0.7071, -0.7071, 0.0], max_forward: 125.0, max_reverse: 110.0}
  - {name: h_front_left, position: [0.35, -0.22, 0.0], direction: [0.7071, 0.7071, 0.0], max_forward: 125.0, max_reverse: 110.0}
  - {name: h_rear_right, position: [-0.35, 0.22, 0.0], direction: [0.7071, 0.7071, 0.0], max_forward: 125.0, max_reverse: 110.0}
  - {name: h_rear_left, position: [-0.35, -0.22, 0.0], direction: [0.7071, -0.7071, 0.0], max_forward: 125.0, max_reverse: 110.0}
  - {name: vertical, position: [0.0, 0.0, 0.0], direction: [0.0, 0.0, 1.0], max_forward: 130.0, max_reverse: 130.0}
thruster_lag: 0.12                    # s, first-order; estimated (larger propellers than a T200's)
limits:
  velocity: [1.0, 0.7, 0.4, 0.5]
  acceleration: [0.3, 0.25, 0.15, 0.3]
  jerk: [0.5, 0.4, 0.3, 0.6]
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
#   vo_timeout: 1.0             # s
#   gate_probability: 0.999
#   history_length: 1.0         # s
#   initial: {position: 0.05, attitude: 0.02, velocity: 0.05, gyro_bias: 1.0e-3, accel_bias: 2.0e-2, heading_bias: 0.01745}
