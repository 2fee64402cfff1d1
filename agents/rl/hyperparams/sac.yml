# SB3 SAC hyperparameters for the soft-arm tasks: an RL Zoo file (see ppo.yml for the
# format), read alike by `python -m rl_zoo3.train --algo sac ... -conf sac.yml` and
# `softarm train --algo sac`.
#
# HER: hindsight relabelling with SB3's HerReplayBuffer (replay_buffer_class), on for
# the goal-conditioned task (SoftArmShapeRandom-v0) and off for the fixed targets,
# where relabelling a fixed goal has nothing to teach.
#
# The default is tuned on C and used on every fixed target: the best of 8 trials of
# `softarm tune --algo sac --target C --trials 8 --timesteps 100000` (trial 8: 0.56 cm at
# 100k env steps, against 7.92 cm for the first guess; results/tuning/sac_C, whose
# searched.yml is the first guess, from SB3's and DisMech-RL's SAC settings: 256-256
# networks, batch 256, tau 0.005, gamma 0.99, one gradient step per vector step).
# Against the first guess: a higher learning rate, 400-300 networks, tau 0.01, a shorter
# horizon (gamma 0.95) and two gradient steps per vector step of the 8 arms (one update
# per four transitions), which makes it about 2x slower per env step.

default: &sac
  policy: MultiInputPolicy
  n_timesteps: 300000
  n_envs: 8
  learning_rate: 8.116967997589119e-04
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  tau: 0.01
  gamma: 0.95
  train_freq: 1
  gradient_steps: 2
  ent_coef: auto
  policy_kwargs: "dict(net_arch=[400, 300], activation_fn=nn.ReLU)"
  normalize:            # VecNormalize on observations only (rewards: SAC's own scale)
    norm_obs: true
    norm_reward: false
    clip_obs: 10.0

SoftArmShapeTip-v0: *sac
SoftArmShapeC-v0: *sac
SoftArmShapeS-v0: *sac
SoftArmShapeU-v0: *sac
# The goal task: the best of the SAC+HER search on its training split (results/tuning/
# sac_random: trial 11 of `softarm tune --algo sac --target random --trials 10 --timesteps
# 100000`, 3.75 cm there and 2.73 cm IQM on the 20 held-out targets, against 11.50 and
# 7.49 cm for the first guess: lr 3e-4, tau 0.005, gamma 0.99, one gradient step,
# learning_starts 4800). The values are best.yml's, digit for digit, so a run from either
# file records the same configuration.
SoftArmShapeRandom-v0:
  <<: *sac
  learning_rate: 5.302132653308523e-04
  batch_size: 512
  tau: 0.02
  gamma: 0.95
  gradient_steps: 4
  policy_kwargs: "dict(net_arch=[256, 256], activation_fn=nn.ReLU)"
  learning_starts: 5000  # HER samples finished episodes: > 8 arms x 300 steps
  replay_buffer_class: HerReplayBuffer
  replay_buffer_kwargs:
    n_sampled_goal: 4
    goal_selection_strategy: future
  env_kwargs:
    random_target_split: train   # the goal task never trains on its 20 held-out targets
