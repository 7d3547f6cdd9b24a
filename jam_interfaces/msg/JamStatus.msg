# Jamming outcome of one step (published by the simulator on /world/jam_status;
# for recording and evaluation only - agents never subscribe to it).

# stamp    = simulated time of the step
# frame_id = "world"
std_msgs/Header header

uint64 run_id           # the simulator run (random, drawn at its start)

uint32 episode          # episode index
uint32 step             # step index

bool[] jammed           # per adversary (index 0 = leader): jammed by at least one jammer
uint8[] jammed_by_count # per adversary: number of jammers whose beam covers it
float64[] rewards       # per jammer: reward r_w of this step
float64[] beam_angles   # per jammer: rad, that jammer's BODY frame, the beam after this step's command (the one that jammed)
