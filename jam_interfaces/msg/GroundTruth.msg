# True adversary states of one step (published by the simulator on
# /world/ground_truth; for recording and evaluation only).

# stamp    = simulated time of the step
# frame_id = "world" (x east, y north, region units)
std_msgs/Header header

uint64 run_id           # the simulator run (random, drawn at its start)

uint32 episode                  # episode index
uint32 step                     # step index

geometry_msgs/Point[] adversaries # per adversary (index 0 = leader): position, WORLD frame, z = 0
float64[] headings                # per adversary: rad, WORLD frame, CCW from +x
