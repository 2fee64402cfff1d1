# SB3 PPO hyperparameters for 8 arms in the native vector env (softarm train --n-envs 8
# --vector native --hyperparams ppo_native8): an RL Zoo file (see ppo.yml for the format).
#
# Tuned on C and used on every task: the best of 8 trials of `softarm tune --algo ppo
# --target C --trials 8 --timesteps 300000` (trial 7: 0.79 cm at 300k env steps, against
# 4.25 cm for the first guess; results/tuning/ppo_C, whose searched.yml is the first
# guess: ppo.yml with n_steps 256 so that a rollout of 8 arms holds 2048 transitions).
# Against the first guess: smaller networks, a lower learning rate, more epochs on
# smaller batches, a wider clip and a shorter horizon (gamma 0.95). It was not tuned on
# S, U or tip; on U it transferred (PPO 1M, seed 0: 0.62 cm, against 5.42 cm with the
# first guess). n_steps is per env: a rollout holds n_steps * n_envs transitions.

default: &ppo
  policy: MultiInputPolicy
  n_timesteps: 1000000
  n_envs: 8
  n_steps: 512          # x 8 arms = 4096 transitions per rollout
  batch_size: 128
  n_epochs: 20
  learning_rate: 5.662164060231093e-05
  gamma: 0.95
  gae_lambda: 0.95
  clip_range: 0.3
  ent_coef: 0.0
  vf_coef: 0.5
  max_grad_norm: 0.5
  policy_kwargs: "dict(net_arch=dict(pi=[64, 64], vf=[64, 64]), log_std_init=-0.056558220397207815, activation_fn=nn.Tanh)"
  normalize:            # VecNormalize on observations and reward (gamma above)
    norm_obs: true
    norm_reward: true
    clip_obs: 10.0
    clip_reward: 10.0

SoftArmShapeTip-v0: *ppo
SoftArmShapeC-v0: *ppo
SoftArmShapeS-v0: *ppo
SoftArmShapeU-v0: *ppo
SoftArmShapeRandom-v0:
  <<: *ppo
  env_kwargs:
    random_target_split: train   # the goal task never trains on its 20 held-out targets
