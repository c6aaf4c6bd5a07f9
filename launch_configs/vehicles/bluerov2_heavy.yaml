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
limits:
  velocity: [0.6, 0.6, 0.4, 0.6]        # x, y, z (m/s), yaw (rad/s)
  acceleration: [0.3, 0.3, 0.2, 0.4]    # m/s^2, rad/s^2
  jerk: [0.6, 0.6, 0.4, 0.8]            # m/s^3, rad/s^3
