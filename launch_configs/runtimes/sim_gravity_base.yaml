# The gravity-base inspection flown by `merrow vehicle` against the simulated vehicle
# (software in the loop): the simulator in its own process paced to real time, the
# control loop (EKF + MPC + vehicle I/O) in the main process, the autonomy in a third.
kind: runtime
name: sim_gravity_base
mission: ../missions/gravity_base_inspection.yaml
duration: 300.0                 # s of real time; null runs to the mission's time limit
vehicle:
  type: sim
  pacing: realtime              # free: on the simulator's clock, as fast as possible (needs processes: false)
  command_timeout: 1.0          # s without a command before the vehicle stops its thrusters
loops:
  control_rate: 20.0            # Hz
  poll_rate: 200.0              # Hz; at least the IMU rate (100 Hz)
  autonomy_rate: 2.0            # Hz
  processes: true               # the autonomy in its own process
failsafes:
  imu_timeout: 0.5              # s
  pressure_timeout: 2.0         # s
  vo_timeout: 5.0               # s
  operator_timeout: 10.0        # s without the operator's heartbeat -> hold station
  operator_surface_after: 60.0  # s more -> surface
  position_std_limit: 3.0       # m
  saturation_time: 8.0          # s
  overrun_limit: 5              # overruns in overrun_window -> PD controller
  overrun_window: 10.0          # s
  battery_min_voltage: 13.5     # V
  shutdown: hold                # or disarm
faults: []
