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
float64 odometry_position    # m along the arc as raw odometry says (scale-corrected, never re-anchored)
uint32 jumps                 # odometry jumps re-anchored on so far
string learned               # what the controller learned of the car, one line (empty: not learning)
float64 learned_dead_time    # s, the learned total dead time (nan: nothing learned yet)
bool learned_active          # the learned model is the one in use
