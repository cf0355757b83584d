"""Calibration plugins: static and reference data -> calibration values.

``imu_static`` (IMU biases and initial levelling), ``imu_growth`` (random-error growth: the
original interval method and Allan deviation), ``gps_static`` (GPS point standard deviation).
"""
