"""Learning: rollout batches (what the trainer consumes), the MAPPO/IPPO learner, and training runs.

Imports nothing of jam_training but the strategy registry (jam_training.strategies).
"""
