# Tuning run sac-crash2 (BrakeCrash-v0): sac-crash1 with twice the env steps and half the gradient
# steps per env step (the same number of updates, twice the data; the env got twice as fast).
BrakeCrash-v0:
  n_envs: 16
  n_timesteps: !!float 3e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  train_freq: 1
  gradient_steps: 2
  learning_rate: !!float 3e-4
  gamma: 0.99
  tau: 0.005
  ent_coef: 'auto_0.1'
  target_entropy: -18.0
  policy_kwargs: "dict(net_arch=[256, 256])"
