# The beam of one jammer as the simulator holds it, published under /jammer_<w>/beam_state.
# Stamp: the step's simulated time.
std_msgs/Header header
uint32 episode          # episode index
uint32 step             # step index: the beam in force for this step
float64 beam_angle      # rad, the jammer's body frame, within [-pi/2, pi/2]
float64 beam_angle_world  # rad, world frame (REP 103: CCW from +x)
float64 beamwidth       # rad, full main-lobe width
uint32 missed_commands  # lockstep commands of this jammer that timed out so far in this run
