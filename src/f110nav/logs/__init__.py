"""Logs: MCAP recording of drives (readable without ROS: rosbags, mcap + mcap-ros2-support)."""
