# UT AUTOmata drive command (topic /ackermann_curvature_drive).
std_msgs/Header header
# Speed [m/s], signed.
float32 velocity
# Curvature [1/m], positive = left.
float32 curvature
