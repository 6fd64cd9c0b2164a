# ppo hyperparameters: ppo.yml with the best trial of study 'ppo-residual_hover-lag'
# (trial 6, mean return 484.782, 300000 steps, 16 envs) in entry 'hover-lag-residual'; written by slungload sweep --export-best.
# Train with: slungload train --algo ppo --scenario hover-lag --residual --hyperparams ppo-residual-tuned_hover-lag.yml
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
  learning_rate: 0.0012910831990336688
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  gamma: 0.995
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.004831308589494585
  vf_coef: 0.6539941023791187
  max_grad_norm: 2.0
  policy_kwargs:
    net_arch: [128, 128]
    activation_fn: tanh
    log_std_init: -0.6510385257041076
