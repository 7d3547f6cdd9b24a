# The best recipe found (docs/results.md, ablation table): current MAPPO practice (Yu et al. 2022,
# "The Surprising Effectiveness of PPO in Cooperative Multi-Agent Games"; Engstrom et al. 2020)
# within the paper's constraints - decentralized execution, one shared actor, each jammer's own
# particle filters. Every field here is an option of the schema (jam_sim/config.py).
filter:
  encoding: relative          # beliefs as seen from the beam: no jump straight ahead, action = feature
  process_noise_std: 0.08     # p_p: the SPEC's 0.03 lags an adversary close to the jammer (fast bearing)
policy:
  log_std_mode: parameter
  log_std_init: -2.0
  init: orthogonal
  input_normalization: true
  jammer_index: true
  adversary_order: own_first  # the heuristic's fixed convention; the index keeps the leader known
  critic_input: both
  critic_hidden: [128, 128]
training:
  separate_optimizers: true
  actor_max_grad_norm: 0.5
  critic_max_grad_norm: 10.0
  value_normalization: true
  value_loss: huber
  huber_delta: 10.0
  clip: 0.2
  epochs: 4
  num_minibatches: 2
  lr_annealing: true
  train_reward: team
  episodes_per_update: 20
