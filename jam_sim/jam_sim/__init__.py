"""jam_sim: the jamming world as a pure, batched library (and, separately, its ROS node)."""
