//! Virtual robot base: wheel odometry, gyro, tilt sensor.
