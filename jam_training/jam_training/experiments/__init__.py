"""Experiments: sweeps, the ablation grid, Ray jobs (cluster), benchmarks, evaluations on Ray or
through the live nodes, and the results report.

The top of jam_training below the command line: may import learning, data, evaluation and live.
"""
