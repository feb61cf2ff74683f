student:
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
pregrasps: benchmarks/data/dfc_program_pairs
iterations: 16
episodes_per_iteration: 8
beta_decay: 0.0
epochs: 8
batch_size: 256
learning_rate: 0.001
perturbation:
  position_noise_m: 0.005
  yaw_noise_deg: 0.0
  friction_range: [0.7, 1.2]
  mass_scale_range: [0.7, 1.3]
cameras:
- width: 160
  height: 120
  focal: !FovDegrees
    y: 45.0
  clipping_near: 0.01
  clipping_far: 500.0
  z_near: 0.1
  z_far: 5.0
  X_PB:
    base_frame: world
    translation: [0.55, 0.0, 0.4]
    rotation: !Rpy
      deg: [-122.4712, 0.0, 90.0]
  X_BC:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  X_BD:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  renderer_name: vtk
  renderer_class: RenderEngineVtk
  background:
    rgba: [0.8, 0.8980392156862745, 1.0, 1.0]
  name: camera0
  fps: 10.0
  capture_offset: 0.0
  output_delay: 0.0
  rgb: true
  depth: true
  label: false
  show_rgb: false
  do_compress: true
  lcm_bus: default
- width: 160
  height: 120
  focal: !FovDegrees
    y: 45.0
  clipping_near: 0.01
  clipping_far: 500.0
  z_near: 0.1
  z_far: 5.0
  X_PB:
    base_frame: world
    translation: [-0.275, 0.476314, 0.4]
    rotation: !Rpy
      deg: [-122.4712, 0.0, -150.0]
  X_BC:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  X_BD:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  renderer_name: vtk
  renderer_class: RenderEngineVtk
  background:
    rgba: [0.8, 0.8980392156862745, 1.0, 1.0]
  name: camera1
  fps: 10.0
  capture_offset: 0.0
  output_delay: 0.0
  rgb: true
  depth: true
  label: false
  show_rgb: false
  do_compress: true
  lcm_bus: default
- width: 160
  height: 120
  focal: !FovDegrees
    y: 45.0
  clipping_near: 0.01
  clipping_far: 500.0
  z_near: 0.1
  z_far: 5.0
  X_PB:
    base_frame: world
    translation: [-0.275, -0.476314, 0.4]
    rotation: !Rpy
      deg: [-122.4712, 0.0, -30.0]
  X_BC:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  X_BD:
    translation: [0.0, 0.0, 0.0]
    rotation: {}
  renderer_name: vtk
  renderer_class: RenderEngineVtk
  background:
    rgba: [0.8, 0.8980392156862745, 1.0, 1.0]
  name: camera2
  fps: 10.0
  capture_offset: 0.0
  output_delay: 0.0
  rgb: true
  depth: true
  label: false
  show_rgb: false
  do_compress: true
  lcm_bus: default
point_cloud:
  num_points: 1024
  workspace_lower: [-0.2, -0.2, -0.01]
  workspace_upper: [0.2, 0.2, 0.4]
  table_margin: 0.005
  voxel_size: 0.004
success_height_m: 0.1
seed: 0
num_workers: 1
