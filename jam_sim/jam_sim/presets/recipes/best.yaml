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
  adversary_order: own_then_unowned  # the heuristic's convention (own = w mod M first), then the adversaries
                                     # no jammer owns in the same slots for every jammer; = own_first at 2v2
  critic_input: both
  critic_hidden: [128, 128]
training:
  # a per-step bandit: adversaries ignore the beams and, with no slew limit (the SPEC's default), a beam
  # can be re-aimed anywhere each step, so no action changes a future state and the immediate reward is
  # the exact objective; the paper's 0.99 only adds about 20 steps of other actions' noise to each
  # advantage (docs/results_notes.md: what it buys at 2v3 and 2v4)
  discount: 0.0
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
