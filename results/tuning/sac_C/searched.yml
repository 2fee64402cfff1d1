# SB3 SAC hyperparameters keyed by task (RL Zoo style). Plain values only: nothing
# here is eval'd. `default` applies to every task; a task's entry overrides it key by
# key (nested mappings merge). Write floats with a dot (3.0e-4).
#
# `her`: hindsight relabelling with SB3's HerReplayBuffer; by default on for the
# goal-conditioned task (random) and off for the fixed targets, where relabelling a
# fixed goal has nothing to teach. A mapping sets its options (n_sampled_goal,
# goal_selection_strategy). The defaults are a first guess from SB3's and DisMech-RL's
# SAC settings (256-256 networks, batch 256, tau 0.005, automatic entropy), not tuned.

default:
  learning_rate: 3.0e-4
  buffer_size: 300000
  learning_starts: 1000
  batch_size: 256
  tau: 0.005
  gamma: 0.99
  train_freq: 1
  gradient_steps: 1
  ent_coef: auto
  policy_kwargs:
    net_arch: [256, 256]
    activation_fn: relu
  normalize:            # VecNormalize on observations only (rewards: SAC's own scale)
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
