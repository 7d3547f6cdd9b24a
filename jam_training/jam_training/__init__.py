"""jam_training: rollouts, MAPPO training, evaluation and the `jam` command line."""
