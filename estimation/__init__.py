"""merrow.estimation: the navigation EKF (IMU prediction, stereo-VO / depth / DVL / fix
updates, model-aided water-current estimate) and its per-sensor measurement models."""
