# Tune the BlueROV2 Heavy's PD gains for two objectives at once, tracking and thrust:
#   merrow tune launch_configs/tuning/bluerov2_pd.yaml --out tune_pd
# NSGA-II searches the Pareto front; the chosen trial is its knee (--trial N exports
# another point). Every key is described in merrow.config.tuning.
kind: tuning
name: bluerov2_pd
description: >-
  The PD controller's position and velocity gains, scored on the mean tracking RMS and the
  mean thrust effort of drawn vehicles in currents, with no collision and no case failing.
vehicle: vehicles/bluerov2_heavy.yaml
training: suites/tuning_pd_training.yaml
heldout: suites/tuning_pd_heldout.yaml

parameters:
  - name: kp_xy
    keys: [pd.kp.0, pd.kp.1]
    low: 3.0
    high: 60.0
    scale: log
  - key: pd.kp.2                      # depth
    low: 5.0
    high: 80.0
    scale: log
  - name: kd_xy
    keys: [pd.kd.0, pd.kd.1]
    low: 6.0
    high: 100.0
    scale: log
  - key: pd.kd.2
    low: 8.0
    high: 120.0
    scale: log

objectives:
  - {metric: tracking_rms, aggregate: mean}
  - {metric: thrust_effort, aggregate: mean}

constraints:
  - {metric: failing_cases, max: 0}
  - {metric: collisions, aggregate: max, max: 0}

search:
  trials: 24
  seed: 0
  batch: 2
  sampler: nsga2
  startup_trials: 8                   # NSGA-II's population
