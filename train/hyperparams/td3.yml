# TD3 hyperparameters keyed by scenario (see ppo.yml for the resolution order and run keys).
default:
  n_timesteps: 50000
  learning_rate: 0.001
  action_noise_std: 0.1
  buffer_size: 200000
  learning_starts: 2000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  eval_freq: 10000
  n_eval_episodes: 5
  checkpoint_freq: 25000
  policy_kwargs:
    net_arch: [64, 64]
    activation_fn: relu

default-residual:
  residual_bound: 3.0
  augment_observation: true
