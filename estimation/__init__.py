"""merrow.estimation: the navigation EKF and its per-sensor measurement models.

The EKF runs the IMU prediction, the stereo-VO / depth / DVL / fix updates and a
model-aided water-current estimate.
"""
