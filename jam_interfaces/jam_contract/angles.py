"""The angle conventions of the contract, in one place: radians, CCW from +x (REP 103).

A beam angle is in [-BEAM_LIMIT, BEAM_LIMIT] (the front half-plane, SPEC.md section 2); a bearing
is wrapped to (-pi, pi]. ANGLE_TOLERANCE is the round-off allowed at either limit. No ROS here:
jam_sim.angles and the pure cores use these, and the codecs check messages against them.
"""
import math

PI = math.pi
TWO_PI = 2.0 * math.pi
BEAM_LIMIT = PI / 2.0
ANGLE_TOLERANCE = 1e-9
BEARING_LIMIT = PI + ANGLE_TOLERANCE  # |bearing| above this is no wrapped angle: refused
