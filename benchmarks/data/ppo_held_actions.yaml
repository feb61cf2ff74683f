policy:
  variant: teacher
  num_objects: 2
  hidden_sizes: [256, 256]
  init_log_std: -1.0
  finger_residual_rad: 0.3
  base_linear_speed_mps: 0.02
  base_angular_speed_radps: 0.05
  rate_hz: 50.0
  action_hold_s: 0.3
  residual: true
ppo:
  gamma: 0.95
  gae_lambda: 0.95
  clip: 0.2
  learning_rate: 1.0e-4
  epochs: 4
  minibatch_size: 128
  value_coef: 0.5
  entropy_coef: 0.0
  max_grad_norm: 1.0
rollout:
  pregrasps: data/graspem
  hand: floating
  episode_s: 1.8
iterations: 400
steps_per_iteration: 384
num_workers: 2
seed: 0
curriculum:
  enabled: true
  phase_starts: [5, 20]
  imprecise_fractions: [0.5, 0.9, 0.9]
reward:
  lift: 10.0
  success: 2.0
  rotation: 0.5
  joints: 0.5
  objects: 5.0
  success_height_m: 0.1
