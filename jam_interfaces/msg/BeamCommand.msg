# One jammer's beam command for one step (published by the agent on
# /jammer_<w>/beam_command). Angles are radians in the jammer's BODY frame.

# stamp    = simulated time of the step the command answers
# frame_id = the jammer's body frame, e.g. "jammer_0/body"
std_msgs/Header header

uint64 run_id         # the run of the Bearings this command answers (the simulator refuses another)

uint32 episode        # episode index
uint32 step           # step index the command is for

float64 delta         # rad, the policy's action: added to the current beam angle
float64 beam_angle    # rad, body frame: the angle the agent expects (slew limit, then clip to [-pi/2, pi/2]);
                      # informative: the simulator applies `delta`
