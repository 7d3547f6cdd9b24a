"""Evaluation: which policies a strategy acts with, and its jamming metrics over evaluation
episodes in this process (mean and 95 % interval over seeds); shipping the default policy.

May import learning, data and the strategy registry; never experiments, live or the command line.
"""
