# Tuning run sac-crash5 (BrakeCrash-v0): sac-crash3 (the shipped entry) with a learning rate falling
# linearly from 6e-4 to 0, so the final policy settles instead of moving between checkpoints.
BrakeCrash-v0:
  n_envs: 16
  n_timesteps: !!float 1.5e5
  policy: 'MlpPolicy'
  normalize: "{'norm_obs': True, 'norm_reward': True}"
  buffer_size: 300000
  learning_starts: 2000
  batch_size: 256
  train_freq: 1
  gradient_steps: 4
  learning_rate: lin_6e-4
  gamma: 0.98
  tau: 0.005
  ent_coef: 'auto_0.1'
  target_entropy: -18.0
  policy_kwargs: "dict(net_arch=[256, 256])"
