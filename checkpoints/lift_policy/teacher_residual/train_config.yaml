policy:
  variant: teacher
  num_objects: 2
  hidden_sizes: [256, 256]
  point_feature_size: 64
  num_points: 256
  init_log_std: -1.5
  finger_residual_rad: 0.3
  base_linear_speed_mps: 0.2
  base_angular_speed_radps: 0.5
  rate_hz: 50.0
  residual: true
ppo:
  gamma: 0.99
  gae_lambda: 0.95
  clip: 0.2
  learning_rate: 0.0001
  epochs: 4
  minibatch_size: 256
  value_coef: 0.5
  entropy_coef: 0.0
  max_grad_norm: 1.0
reward:
  lift: 10.0
  success: 2.0
  rotation: 0.5
  joints: 0.5
  objects: 5.0
  success_height_m: 0.1
rollout:
  pregrasps: benchmarks/data/dfc_program_pairs
  hand: floating
  episode_s: 1.8
  controller:
    controller: model_based
    rate_hz: 50.0
    squeeze_s: 0.3
    lift_height_m: 0.15
    lift_s: 1.0
    hold_s: 0.5
    squeeze_offset_rad: 0.4
    closing_offset_rad: 0.2
    min_normal_force_n: 6.0
    design_friction: 0.6
    pyramid_sides: 8
    torque_margin: 0.95
    max_offset_rad: 0.8
    start_time_s: 0.0
iterations: 400
steps_per_iteration: 720
num_workers: 1
seed: 0
curriculum:
  enabled: true
  phase_starts: [50, 150]
  imprecise_fractions: [0.0, 0.5, 0.9]
  imprecise:
    position_noise_m: 0.01
    yaw_noise_deg: 0.0
    friction_range: [0.7, 1.2]
    mass_scale_range: [0.7, 1.3]
