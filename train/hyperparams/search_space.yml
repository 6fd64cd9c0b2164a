# Optuna search spaces of `slungload sweep`, keyed by algo (see train/sweep.py).
# Each trial samples every entry and applies it over the scenario's resolved entry of <algo>.yml.
#   {type: float, low, high[, log: true][, step]}    suggest_float (log: log-uniform)
#   {type: int, low, high[, log: true][, step]}      suggest_int
#   {type: categorical, choices: [...]}              suggest_categorical (numbers, strings, booleans)
#   {type: categorical, choices: {label: value}}     the trial records the label (for lists such as net_arch)
# A dotted name sets a nested key and keeps the mapping's other keys (policy_kwargs.activation_fn stays).
# Run keys of <algo>.yml (residual_bound, action_noise_std, ...) may be searched too.
# PPO: a sampled batch_size larger than n_steps x n_envs is cut to one rollout.
ppo:
  learning_rate: {type: float, low: 1.0e-5, high: 3.0e-3, log: true}
  n_steps: {type: categorical, choices: [64, 128, 256, 512]}
  batch_size: {type: categorical, choices: [64, 128, 256, 512]}
  n_epochs: {type: categorical, choices: [3, 5, 10, 20]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99, 0.995, 0.999]}
  gae_lambda: {type: categorical, choices: [0.8, 0.9, 0.95, 0.98, 1.0]}
  clip_range: {type: categorical, choices: [0.1, 0.2, 0.3]}
  ent_coef: {type: float, low: 1.0e-8, high: 1.0e-2, log: true}
  vf_coef: {type: float, low: 0.25, high: 1.0}
  max_grad_norm: {type: categorical, choices: [0.3, 0.5, 1.0, 2.0]}
  policy_kwargs.net_arch:
    type: categorical
    choices: {small: [64, 64], medium: [128, 128], deep: [64, 64, 64]}
  policy_kwargs.log_std_init: {type: float, low: -2.0, high: 0.0}

sac:
  learning_rate: {type: float, low: 1.0e-5, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [64, 128, 256, 512]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99, 0.995, 0.999]}
  tau: {type: categorical, choices: [0.001, 0.005, 0.01, 0.02]}
  train_freq: {type: categorical, choices: [1, 4, 8]}
  gradient_steps: {type: categorical, choices: [1, 2, 4]}
  policy_kwargs.net_arch:
    type: categorical
    choices: {small: [64, 64], medium: [256, 256], deep: [128, 128, 128]}

td3:
  learning_rate: {type: float, low: 1.0e-5, high: 3.0e-3, log: true}
  batch_size: {type: categorical, choices: [64, 128, 256, 512]}
  gamma: {type: categorical, choices: [0.95, 0.98, 0.99, 0.995, 0.999]}
  tau: {type: categorical, choices: [0.001, 0.005, 0.01, 0.02]}
  train_freq: {type: categorical, choices: [1, 4, 8]}
  action_noise_std: {type: float, low: 0.05, high: 0.5}
  policy_kwargs.net_arch:
    type: categorical
    choices: {small: [64, 64], medium: [256, 256], deep: [128, 128, 128]}
