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

# No task-specific tuning yet.
tip: {}
C: {}
S: {}
U: {}
random: {}
