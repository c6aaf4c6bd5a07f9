"""Stereo vision front end: OpenCV depth and visual odometry from camera images."""
