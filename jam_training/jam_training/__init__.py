"""jam_training: MAPPO training, evaluation, the live loop, experiments and the `jam` command line.

Parts, each importing only some of the ones before it (tests/test_structure.py's PARTS lists which):
  strategies   the one strategy registry (plain data; imports nothing of jam_training)
  console      printing for the command line (imports nothing of jam_training)
  learning     rollout batches, the MAPPO/IPPO learner, training runs
  data         rollout batches read from recorded bags
  evaluation   policy lookup, in-process evaluation, shipping the default policy
  live         `jam up`, the record-train-swap loop, hot swaps (learning and data, not evaluation)
  experiments  sweeps, ablation, Ray jobs, benchmarks, evaluations on Ray or through the live nodes, report
  marl         the task for TorchRL / BenchMARL (optional extra)
  arguments    the `jam` command's flags (strategies and console only)
  cli          the `jam` command: each subcommand calls into the parts above
"""
