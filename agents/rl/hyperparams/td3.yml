# SB3 TD3 hyperparameters keyed by task (RL Zoo style); see sac.yml for the format
# and `her`. `action_noise_std`: Gaussian exploration noise on the normalised action.
# A first guess from SB3's defaults, not tuned.

default:
  learning_rate: 1.0e-3
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  target_policy_noise: 0.2
  target_noise_clip: 0.5
  action_noise_std: 0.1
  policy_kwargs:
    net_arch: [256, 256]
    activation_fn: relu
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0

tip: {}
C: {}
S: {}
U: {}
random:
  learning_starts: 4800  # HER samples finished episodes: > 8 arms x 300 steps
  her:
    n_sampled_goal: 4
    goal_selection_strategy: future
