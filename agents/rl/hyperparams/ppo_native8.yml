# SB3 PPO hyperparameters for 8 arms in the native vector env (--n-envs 8 --vector
# native): ppo.yml with n_steps scaled so that a rollout holds the same 2048 transitions.
#
# Plain values only: nothing here is eval'd. `default` applies to every task; a task's
# entry overrides it key by key (nested mappings merge). `activation_fn` is a name
# (tanh, relu, elu, leaky_relu). Write floats with a dot (3.0e-4): YAML 1.1 reads 3e-4
# as a string, which the loader rejects.
#
# The defaults are the configuration measured in DESIGN.md section 5 (one reachable
# shape, 20 elements: final error below 1 cm at about 205k env steps, plateau
# 5.5-7.4 mm). n_steps is per env: the rollout holds n_steps * n_envs transitions.

default:
  n_steps: 256          # x 8 arms = 2048 transitions per rollout, as ppo.yml's 1024 x 2 envs
  batch_size: 256
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs:
    net_arch:
      pi: [256, 256]
      vf: [256, 256]
    log_std_init: -1.0
    activation_fn: tanh
  normalize:            # VecNormalize on observations and reward (gamma above)
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
    clip_reward: 10.0

tip: {}
# C: the best of 8 trials of `softarm tune --algo ppo --target C --trials 8 --timesteps
# 300000` (trial 7: 0.79 cm at 300k env steps against the shipped default's 4.25 cm;
# results/tuning/ppo_C). Smaller networks, a lower learning rate, more epochs on
# smaller batches, a wider clip and a shorter horizon (gamma 0.95).
C: &tuned_on_C
  n_steps: 512
  batch_size: 128
  n_epochs: 20
  learning_rate: 5.662164060231093e-05
  gamma: 0.95
  clip_range: 0.3
  policy_kwargs:
    net_arch:
      pi: [64, 64]
      vf: [64, 64]
    log_std_init: -0.056558220397207815
S: {}
# U: C's tuned entry, transferred (not tuned on U): PPO 1M on U ends 0.62 cm with it
# (0.48-0.75 cm over its last 10 evaluations), against 5.42 cm with the default (seed 0).
U: *tuned_on_C
random: {}
