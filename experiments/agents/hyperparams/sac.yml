# SAC hyperparameters in the RL Baselines3 Zoo format (one entry per environment id).
# Read by `brake-env train --algo sac` and by `python -m rl_zoo3.train --algo sac
# --gym-packages brake_env -conf experiments/agents/hyperparams/sac.yml`.
# How these were chosen: experiments/agents/README.md ("Tuning").

BrakePosture-v0: &posture
  # One-step episodes: Q(s, a) is the episode reward itself, a regression on the replay buffer.
  # Tuned (README "Tuning", run sac3): one gradient step per episode, a small initial entropy
  # bonus and a low entropy target, so the policy's noise does not push the mean away from the
  # optimum, which lies on the braking and heel-distance constraints.
  n_envs: 16
  n_timesteps: !!float 2.2e4
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  buffer_size: 100000
  learning_starts: 256
  batch_size: 256
  train_freq: 1
  gradient_steps: 16
  learning_rate: !!float 3e-3
  gamma: 0.99
  tau: 0.02
  ent_coef: 'auto_0.1'
  target_entropy: -18.0
  policy_kwargs: "dict(net_arch=[64, 64])"

BrakeCrash-v0: &crash
  # Tuned after the first full runs (README "BrakeCrash-v0 SAC", runs sac-crash1 to 4): the
  # posture entry's entropy settings (-6.0 -> -4.4), a horizon of about 50 control steps,
  # gamma 0.98, enough to link the posture before impact to the crash peaks (-4.4 -> -3.6),
  # and 3-step returns (seed 2: -4.7 -> -3.2).
  n_envs: 16
  n_timesteps: !!float 1.5e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  train_freq: 1
  gradient_steps: 4
  learning_rate: !!float 3e-4
  gamma: 0.98
  n_steps: 3
  tau: 0.005
  ent_coef: 'auto_0.1'
  target_entropy: -18.0
  policy_kwargs: "dict(net_arch=[256, 256])"

# v1 (the crash-fidelity physics of issue 24): the same hyperparameters, retuning pending.
BrakePosture-v1: *posture
BrakeCrash-v1: *crash
