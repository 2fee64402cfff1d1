# SAC hyperparameters tuned on task C by `softarm tune` (Optuna, 8 finished trials of 100000 env steps, seed 0, 8 arms).
# Best: trial 8, 0.56 cm (mean final error of the last 3 evaluations). Searched around sac.yml.
default:
  learning_rate: 0.0003
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch:
    - 256
    - 256
    activation_fn: relu
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0
C:
  learning_rate: 0.0008116967997589119
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  tau: 0.01
  gamma: 0.95
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs:
    net_arch:
    - 400
    - 300
    activation_fn: relu
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0
