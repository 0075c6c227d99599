# PPO hyperparameters in the RL Baselines3 Zoo format (one entry per environment id).
# Read by `brake-env train --algo ppo` and by `python -m rl_zoo3.train --algo ppo
# --gym-packages brake_env -conf experiments/agents/hyperparams/ppo.yml`.
# How these were chosen: experiments/agents/README.md ("Tuning").

BrakePosture-v0: &posture
  # One-step episodes: every env step is a whole episode (braking trial + crash, ~25 ms of a
  # core), so a rollout of n_envs x n_steps = 256 episodes is one batch of 256 bandit samples.
  n_envs: 32
  # Tuned (README "Tuning", run ppo2): a wide start (sigma 1 in action units) reaches the
  # muscles that the optimum switches fully on or off; lr and clip sized for bandit updates.
  n_timesteps: !!float 3e4
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 8
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: lin_3e-3
  clip_range: 0.3
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=0.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

BrakeCrash-v0: &crash
  # 100 Hz control, ~115 steps per episode; 32 rows stepped in one compiled call.
  n_envs: 32
  n_timesteps: !!float 1.2e6
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 128
  batch_size: 512
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=-1.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"

# v1 (the crash-fidelity physics of issue 24): the same hyperparameters, retuning pending.
BrakePosture-v1: *posture
BrakeCrash-v1: *crash
