# Search space of the residual-PPO RMSE sweep (issue 12): search_space.yml's PPO entry plus the
# residual's authority residual_bound [N per axis]. Used as
#   slungload sweep --algo ppo --scenario hover-lag --residual --objective rmse \
#       --search-space train/hyperparams/search_space_residual.yml
ppo:
  learning_rate: {type: float, low: 1.0e-05, high: 0.003, log: true}
  n_steps:
    type: categorical
    choices: [64, 128, 256, 512]
  batch_size:
    type: categorical
    choices: [64, 128, 256, 512]
  n_epochs:
    type: categorical
    choices: [3, 5, 10, 20]
  gamma:
    type: categorical
    choices: [0.95, 0.98, 0.99, 0.995, 0.999]
  gae_lambda:
    type: categorical
    choices: [0.8, 0.9, 0.95, 0.98, 1.0]
  clip_range:
    type: categorical
    choices: [0.1, 0.2, 0.3]
  ent_coef: {type: float, low: 1.0e-08, high: 0.01, log: true}
  vf_coef: {type: float, low: 0.25, high: 1.0}
  max_grad_norm:
    type: categorical
    choices: [0.3, 0.5, 1.0, 2.0]
  policy_kwargs.net_arch:
    type: categorical
    choices:
      small: [64, 64]
      medium: [128, 128]
      deep: [64, 64, 64]
  policy_kwargs.log_std_init: {type: float, low: -2.0, high: 0.0}
  residual_bound: {type: float, low: 2.0, high: 8.0}
