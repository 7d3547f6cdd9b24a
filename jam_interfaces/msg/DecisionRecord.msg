# What one agent decided at one step and why (published by the agent on
# /jammer_<w>/decision), so that a recorded bag holds all a trainer needs.

# stamp    = simulated time of the step
# frame_id = the jammer's body frame, e.g. "jammer_0/body"
std_msgs/Header header

uint64 run_id         # the run of the Bearings this decision answers

uint32 episode        # episode index
uint32 step           # step index

string agent          # agent / jammer name, e.g. "jammer_0"

# The actor's input vector, in the loaded policy's own input format (its checkpoint names it, not
# the scenario): [phi_w, the features of each adversary in the policy's adversary order, then the
# belief changes and the one-hot jammer index if the policy uses them]; jam_interfaces/README.md
# lists the encodings.  Angles in rad, body frame; variances are circular variances in [0, 1].
float32[] belief_input

float64 action        # rad, the delta added to the beam angle (before clipping)
float64 log_prob      # natural log of the policy density of `action` (nats)
string policy_version # identifier of the frozen actor that produced the action
