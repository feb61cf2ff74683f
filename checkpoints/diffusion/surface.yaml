denoiser:
  surface_features: true
