# PPO hyperparameters keyed by benchmark-suite scenario (rl-zoo style).
# Resolution: default <- default-residual (residual runs) <- <scenario> <- <scenario>-residual.
# Run keys (not passed to PPO): n_envs, n_timesteps, residual_bound [N per axis],
# augment_observation, eval_freq, n_eval_episodes, checkpoint_freq.
default:
  n_envs: 16
  n_timesteps: 1000000
  n_steps: 256            # 16 x 256 = 4096 steps per rollout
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
    log_std_init: -1.0    # std 0.37 of the action half-range

default-residual:
  n_timesteps: 1000000
  residual_bound: 3.0     # N per axis; ~0.2 of the hover force (15.6 N)
  augment_observation: true
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: tanh
    log_std_init: -1.0    # residual exploration ~ +-1 N at the start

hover-lag: {}
unknown-mass: {}
