# SB3 TD3 hyperparameters for the soft-arm tasks: an RL Zoo file (see ppo.yml for the
# format, sac.yml for HER). Exploration: Gaussian noise (noise_type normal) of std
# noise_std on the normalised action, sized from the env's action space.
# A first guess from SB3's defaults, not tuned.

default: &td3
  policy: MultiInputPolicy
  n_timesteps: 300000
  n_envs: 8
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
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ReLU)"
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0

SoftArmShapeTip-v0: *td3
SoftArmShapeC-v0: *td3
SoftArmShapeS-v0: *td3
SoftArmShapeU-v0: *td3
SoftArmShapeRandom-v0:
  <<: *td3
  learning_starts: 4800  # HER samples finished episodes: > 8 arms x 300 steps
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs:
    n_sampled_goal: 4
    goal_selection_strategy: future
  env_kwargs:
    random_target_split: train   # the goal task never trains on its 20 held-out targets
