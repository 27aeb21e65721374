# Small and fast: the README's default. 24 frames of the COSMO-like target at 480x300 (SPEED's field of view:
# 17.6 mm lens, pixels 4x SPEED's), rendered in a few minutes on 2 CPU cores.
schema_version: 1
name: demo
dataset:
  frames: 24
  seed: 7
  splits: {train: 0.75, validation: 0.25}
camera:
  preset: custom
  width: 480
  height: 300
  focal_length_mm: 17.6
  pixel_pitch_um: 23.44
target:
  asset: cosmo
pose:
  distance: {mean_m: 36.0, sigma_m: 10.0, min_m: 36.0, max_m: 70.0}
  offset: {sigma_frac: [0.15, 0.15], constraint: keypoints, margin_px: 4}
scene: {name: earth_orbit}
render: {samples: 8, quality: standard}
postprocess:
  glare: {size_px: 4}
  blur: {sigma_px: 0.5}
output: {layout: speedplus}
