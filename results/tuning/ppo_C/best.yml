# PPO hyperparameters tuned on task C by `softarm tune` (Optuna, 8 trials of 300000 env steps, seed 0, 8 arms).
# Best: trial 7, 0.79 cm (mean final error of the last 3 evaluations). Searched around ppo_native8.yml.
default:
  n_steps: 256
  batch_size: 256
  n_epochs: 10
  learning_rate: 0.0003
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
      pi:
      - 256
      - 256
      vf:
      - 256
      - 256
    log_std_init: -1.0
    activation_fn: tanh
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
    clip_reward: 10.0
C:
  n_steps: 512
  batch_size: 128
  n_epochs: 20
  learning_rate: 5.662164060231093e-05
  gamma: 0.95
  gae_lambda: 0.95
  clip_range: 0.3
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
      pi:
      - 64
      - 64
      vf:
      - 64
      - 64
    log_std_init: -0.056558220397207815
    activation_fn: tanh
  normalize:
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
    clip_reward: 10.0
