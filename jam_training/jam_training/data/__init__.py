"""Data: rollout batches read from recorded bags (the live loop trains on them).

Imports learning (RolloutBatch) and nothing above it.
"""
