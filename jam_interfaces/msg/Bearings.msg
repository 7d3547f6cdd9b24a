# One jammer's observation for one simulation step (published by the simulator
# on /jammer_<w>/bearings). All angles are radians in the jammer's BODY frame:
# 0 = the jammer's facing direction, positive counter-clockwise (REP 103); under the `mirror`
# frame convention a jammer facing -x uses a reflected frame (positive = clockwise in the world).

# stamp    = simulated time of this step (same clock as /clock)
# frame_id = the jammer's body frame, e.g. "jammer_0/body"
std_msgs/Header header

uint64 run_id         # the simulator run (random, drawn at its start); a new id = a new run: episodes restart

uint32 episode        # episode index
uint32 step           # step index within the episode (0-based)

float64 beam_angle    # rad, body frame, exact (no noise); within [-pi/2, pi/2]

# rad, body frame, one per adversary (index 0 = leader), noisy:
# true bearing + N(0, noise_std^2), wrapped to (-pi, pi]. NaN = no measurement.
float64[] bearings

float64 noise_std     # rad, standard deviation of the bearing noise (p_m)
