"""The live system: `jam up` (the nodes as OS processes), the record-train-swap loop, hot swaps.

May import learning, data and the strategy registry; never evaluation, experiments or the command line.
"""
