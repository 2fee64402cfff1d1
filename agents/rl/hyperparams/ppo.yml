# SB3 PPO hyperparameters for the soft-arm tasks: an RL Zoo file, read alike by
#   python -m rl_zoo3.train --algo ppo --gym-packages soft_shape_envs --env SoftArmShapeC-v0 \
#       -conf agents/rl/hyperparams/ppo.yml
#   softarm train --algo ppo --target C
# One entry per task env id (soft_shape_envs.tasks.task_env_id); `default` serves any
# other id (SoftArmShape-v0, a plugin's task). Entries share their values through YAML
# anchors (&ppo, <<: *ppo). Write floats with a dot (3.0e-4): YAML 1.1 reads 3e-4 as a
# string. softarm parses `policy_kwargs` without eval: dict(...), lists, numbers and
# torch.nn activations (nn.Tanh) only.
#
# The configuration measured in DESIGN.md section 5 (one reachable shape, 20 elements,
# 2 envs: final error below 1 cm at about 205k env steps, plateau 5.5-7.4 mm). n_steps
# is per env: a rollout holds n_steps * n_envs transitions. For 8 arms in the native
# vector env, keep the rollout size: ppo_native8.yml.

default: &ppo
  policy: MultiInputPolicy
  n_timesteps: 1000000
  n_envs: 2
  n_steps: 1024
  batch_size: 256
  n_epochs: 10
  learning_rate: 3.0e-4
  gamma: 0.99
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[256, 256], vf=[256, 256]), log_std_init=-1.0, activation_fn=nn.Tanh)"
  normalize:            # VecNormalize on observations and reward (gamma above)
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
    clip_reward: 10.0

# No task-specific tuning yet: every task uses the measured default.
SoftArmShapeTip-v0: *ppo
SoftArmShapeC-v0: *ppo
SoftArmShapeS-v0: *ppo
SoftArmShapeU-v0: *ppo
SoftArmShapeRandom-v0:
  <<: *ppo
  env_kwargs:
    random_target_split: train   # the goal task never trains on its 20 held-out targets
