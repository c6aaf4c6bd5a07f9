kind: mission
name: gravity_base_inspection
scenario: ../scenarios/gravity_base.yaml
time_limit: 1200.0
seed: 0
operator: {type: none}
autonomy:
  strategy: shared_autonomy
  timeout: 20.0
