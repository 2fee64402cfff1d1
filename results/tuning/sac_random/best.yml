# SAC hyperparameters tuned on task random by `softarm tune` (Optuna, 10 finished trials of 100000 env steps, seed 0, 8 arms).
# Best: trial 11, 3.75 cm (mean final error of the last 3 evaluations). Searched around sac.yml. An RL Zoo file (softarm train --hyperparams best.yml; python -m rl_zoo3.train -conf best.yml).
SoftArmShapeRandom-v0:
  policy: MultiInputPolicy
  n_timesteps: 300000
  n_envs: 8
  learning_rate: 0.0005302132653308523
  buffer_size: 300000
  learning_starts: 5000
  batch_size: 512
  tau: 0.02
  gamma: 0.95
  train_freq: 1
  gradient_steps: 4
  ent_coef: auto
  policy_kwargs: dict(net_arch=[256, 256], activation_fn=nn.ReLU)
  normalize:
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs:
    n_sampled_goal: 4
    goal_selection_strategy: future
  env_kwargs:
    random_target_split: train
