"""Vehicle and sensor models: kinematics, odometry, ranging, planned slave paths and noise draws."""
