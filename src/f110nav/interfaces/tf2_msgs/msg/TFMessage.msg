# The standard tf2_msgs/TFMessage (topic /tf), for ROS 2 installs from pip that lack it.
geometry_msgs/TransformStamped[] transforms
