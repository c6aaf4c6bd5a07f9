# Tune the BlueROV2 Heavy's MPC weights under model mismatch and currents of 0-0.4 m/s:
#   merrow tune launch_configs/tuning/bluerov2_mpc.yaml --out tune_mpc --export bluerov2_heavy.tuned.yaml
# (`merrow validate` checks it; every key is described in merrow.config.tuning). A
# parameter names keys of the vehicle file as --set does; one element of a vector by its
# index, several keys that share one value as `keys:`.
kind: tuning
name: bluerov2_mpc
description: >-
  The position, velocity and thrust weights of the MPC, scored on the mean tracking RMS of
  drawn vehicles in currents, with no collision, no case failing and the heading kept.
vehicle: vehicles/bluerov2_heavy.yaml
training: suites/tuning_mpc_training.yaml
heldout: suites/tuning_mpc_heldout.yaml

parameters:
  - name: position_weight_xy
    keys: [mpc.position_weight.0, mpc.position_weight.1]   # x and y alike: the structure decides the direction
    low: 50.0
    high: 5000.0
    scale: log
  - key: mpc.position_weight.2                             # depth
    low: 50.0
    high: 5000.0
    scale: log
  - key: mpc.position_weight.3                             # yaw
    low: 10.0
    high: 1000.0
    scale: log
  - name: velocity_weight_xyz
    keys: [mpc.velocity_weight.0, mpc.velocity_weight.1, mpc.velocity_weight.2]
    low: 1.0
    high: 100.0
    scale: log
  - key: mpc.thrust_weight
    low: 1.0e-5
    high: 1.0e-3
    scale: log

objectives:
  - {metric: tracking_rms, aggregate: mean}

constraints:
  - {metric: failing_cases, max: 0}        # every case as its suite expects (all must pass)
  - {metric: collisions, max: 0}
  # The objective is the position; the heading, which points the camera, must stay within
  # about 3 deg RMS on every case (the vehicle file's weights give up to 2.5 deg here).
  - {metric: yaw_rms, max: 0.05}

search:
  trials: 40
  seed: 0
  batch: 2
  startup_trials: 8        # random trials (the first is the vehicle file's values), then TPE
