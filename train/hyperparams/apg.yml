# APG: short-horizon analytic policy gradients through the differentiable torch engine
# (train/apg.py), keyed by benchmark-suite scenario like ppo.yml.
# Resolution: default <- default-residual (residual runs) <- <scenario> <- <scenario>-residual.
# Tuned by hand on this 2-core machine (1 torch thread), 3 seeds per scenario.
default:
  n_envs: 128             # sub-envs of the torch engine (float32, differentiable, SAME_STEP autoreset)
  horizon: 32             # truncated-BPTT window [steps]; the state is detached between windows
  long_horizon: 64        # the window after long_horizon_after env steps (finer credit for slow modes)
  long_horizon_after: 600000
  n_timesteps: 3000000
  learning_rate: 0.005    # Adam
  lr_final_fraction: 0.1  # linear decay to 0.1 x learning_rate over lr_decay_steps env steps
  lr_decay_steps: 3000000 # (the schedule of a full run; a shorter --timesteps run follows its start)
  max_grad_norm: 1.0      # global-norm gradient clipping
  hidden: [64, 64]
  activation: tanh
  dtype: float32
  compile_env: true       # the engine's step kernel under torch.compile (eager is ~4x slower)
  compile_policy: false
  warmup_steps: 3         # untimed steps that compile every graph before training starts
  barrier_weight: 0.5     # smooth penalty near the 60 deg cable-angle termination (see apg.py)
  barrier_fraction: 0.75
  eval_freq: 500000       # env steps between evaluations on the validation seeds (10000 + seed)
  n_eval_episodes: 20

default-residual:
  residual_bound: 3.0     # N per axis, as the PPO residuals
  learning_rate: 0.003
  compile_policy: true    # the reference law + features + MLP as one graph (~1.8x faster here)

hover:
  horizon: 24
  n_timesteps: 1500000
  lr_decay_steps: 1500000
hover-lag:
  n_envs: 64              # twice the updates per env-step: reference return in 3.5-4 s, against 3.5-5.5 s with 128
hover-lag-residual:
  n_envs: 128             # as shipped (apg-residual_hover-lag_s*)
unknown-mass:
  n_timesteps: 2000000
  lr_decay_steps: 2000000
