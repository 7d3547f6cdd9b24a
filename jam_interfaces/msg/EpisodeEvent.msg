# Episode lifecycle event (published by the simulator on /world/episode).

uint8 START=0
uint8 END=1
uint8 ABORT=2

# stamp    = simulated time of the event
# frame_id = "world"
std_msgs/Header header

uint64 run_id     # the simulator run (random, drawn at its start): (run_id, episode) names an episode

uint32 episode    # episode index
uint8 event       # one of START, END, ABORT
uint32 steps      # steps completed so far (0 at START, episode length at END)
int64 seed        # RNG seed of the episode
string scenario   # scenario / preset name
