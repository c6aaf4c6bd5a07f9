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
limits:
  velocity: [1.0, 0.7, 0.4, 0.5]
  acceleration: [0.3, 0.25, 0.15, 0.3]
  jerk: [0.5, 0.4, 0.3, 0.6]
