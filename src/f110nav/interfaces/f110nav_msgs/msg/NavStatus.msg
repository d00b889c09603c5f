# What the f110nav navigation node is doing (published once per control period).
std_msgs/Header header
string phase                 # idle, no_odometry, stale, accelerate, cruise, brake, settle, correct, done
string reason
float64 goal                 # m along the arc
float64 curvature            # 1/m
float64 measured_position    # m, at the newest odometry (estimated)
float64 predicted_position   # m, when the new command takes effect
float64 predicted_speed      # m/s, when the new command takes effect
float64 distance_to_go       # m
float64 command_velocity     # m/s, sent this period
bool done
uint32 rejected_odometry
