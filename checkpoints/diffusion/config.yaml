representation: keypoints
palm_direction_axis_H: [0.0, 0.0, 1.0]
length_scale: 0.1
num_contacts: 3
point_cloud_seed: 0
point_bank_size: 2048
exclude_held_out: true
encoder:
  num_points: 256
  num_centres: [64, 16]
  radii: [0.02, 0.04]
  num_neighbours: [16, 16]
  widths: [32, 64]
  views_per_object: 32
denoiser:
  width: 128
  depth: 3
  heads: 4
  mlp_ratio: 2
  object_embedding: true
  object_embedding_width: 32
  max_objects: 3
  surface_features: true
schedule:
  num_steps: 100
  beta_schedule: cosine
  beta_start: 0.0001
  beta_end: 0.01
  clip_x0: 4.0
  sampling_steps: 50
train:
  steps: 8000
  batch_size: 64
  learning_rate: 0.0005
  warmup_steps: 200
  weight_decay: 0.0
  grad_clip: 1.0
  ema_decay: 0.999
  seed: 0
  checkpoint_every: 500
  log_every: 50
  validation_fraction: 0.05
  threads: 1
