# The beam of one jammer as the simulator holds it, published under /jammer_<w>/beam_state.
# Stamp: the step's simulated time. The beam in force when step t is observed, i.e. before the
# command for step t (the same angle as Bearings.beam_angle of step t).
std_msgs/Header header

uint64 run_id           # the simulator run (random, drawn at its start)
uint32 episode          # episode index
uint32 step             # step index: the beam in force for this step
float64 beam_angle      # rad, the jammer's body frame, within [-pi/2, pi/2]
float64 beam_angle_world  # rad, world frame (REP 103: CCW from +x), wrapped to (-pi, pi]
float64 beamwidth       # rad, full main-lobe width
uint32 missed_commands  # steps so far in this run at which no command of this jammer was applied (lockstep: timeouts)
