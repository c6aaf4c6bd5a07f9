kind: mission
name: gravity_base_fleet
scenario: ../scenarios/gravity_base.yaml
time_limit: 1800.0
seed: 0
operator: {type: none}
autonomy:
  strategy: shared_autonomy
  timeout: 20.0
# Three BlueROV2 Heavy around the foundation, 32 m deep, each facing it; one shared map.
fleet:
  shared_map: true
  separation_margin: 1.0
  claim_radius: 4.0
  vehicles:
    - {name: rov1, initial_pose: {position: [-8.0, 0.0, 32.0], rpy_deg: [0.0, 0.0, 0.0]}}
    - {name: rov2, initial_pose: {position: [8.0, 0.0, 32.0], rpy_deg: [0.0, 0.0, 180.0]}}
    - {name: rov3, initial_pose: {position: [0.0, 8.0, 32.0], rpy_deg: [0.0, 0.0, -90.0]}, vehicle: ../vehicles/bluerov2_heavy.yaml}
