BrakePosture-v0:
  n_envs: 32
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  n_steps: 8
  batch_size: 64
  n_epochs: 10
  gamma: 0.99
  gae_lambda: 0.95
  learning_rate: !!float 3e-3
  clip_range: 0.3
  ent_coef: 0.0
  policy_kwargs: "dict(log_std_init=0.0, net_arch=dict(pi=[64, 64], vf=[64, 64]))"
