BrakePosture-v0:
  n_envs: 16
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
  policy_kwargs: "dict(net_arch=[64, 64])"
