variant: student
num_objects: 2
hidden_sizes: [256, 256]
point_feature_size: 64
num_points: 256
init_log_std: -1.0
finger_residual_rad: 0.3
base_linear_speed_mps: 0.2
base_angular_speed_radps: 0.5
rate_hz: 50.0
residual: true
