# ppo hyperparameters: ppo.yml with the best trial of study 'ppo-residual-rmse_hover-lag'
# (trial 12, mean validation RMSE 0.162695 m, 300000 steps, 16 envs) in entry 'hover-lag-residual'; written by slungload sweep --export-best.
# Train with: slungload train --algo ppo --scenario hover-lag --residual --hyperparams ppo-residual-rmse_hover-lag.yml
default:
  n_envs: 16
  n_timesteps: 1000000
  n_steps: 256
  batch_size: 512
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  eval_freq: 32768
  n_eval_episodes: 10
  checkpoint_freq: 250000
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0
default-residual:
  n_timesteps: 1000000
  residual_bound: 3.0
  augment_observation: true
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0
hover-lag: {}
unknown-mass: {}
hover-lag-residual:
  learning_rate: 0.0006548443353622345
  n_steps: 512
  batch_size: 128
  n_epochs: 3
  gamma: 0.98
  gae_lambda: 1.0
  clip_range: 0.3
  ent_coef: 0.00102946434993846
  vf_coef: 0.28188299935479366
  max_grad_norm: 1.0
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: tanh
    log_std_init: -1.2494623049941551
  residual_bound: 6.849716748795574
