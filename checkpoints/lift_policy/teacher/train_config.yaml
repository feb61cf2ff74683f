policy:
  variant: teacher
  num_objects: 2
  hidden_sizes: [128, 128]
  point_feature_size: 64
  num_points: 256
  init_log_std: -1.0
  finger_residual_rad: 0.3
  base_linear_speed_mps: 0.2
  base_angular_speed_radps: 0.5
  rate_hz: 50.0
ppo:
  gamma: 0.99
  gae_lambda: 0.95
  clip: 0.2
  learning_rate: 0.0003
  epochs: 4
  minibatch_size: 180
  value_coef: 0.5
  entropy_coef: 0.0
  max_grad_norm: 1.0
reward:
  lift: 10.0
  success: 2.0
  rotation: 0.5
  joints: 0.5
  objects: 5.0
  success_height_m: 0.15
rollout:
  pregrasps: tests/data/pregrasps_small.yaml
  hand: floating
  episode_s: 1.8
iterations: 25
steps_per_iteration: 720
num_workers: 2
seed: 0
