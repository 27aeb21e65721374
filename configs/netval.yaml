# The dataset behind the reference-network measurements in docs/network.md: CPD's scenario (COSMO-like target,
# Earth backgrounds, distances 36-70 m, SPEED's field of view) at 640x400 (pixels 3x SPEED's), large enough for
# the pose network to learn on a CPU-only machine. `cpdgen render configs/netval.yaml --out data/netval
# --backend mitsuba` renders it in about 20 minutes on 2 cores (Mitsuba llvm_ad_rgb).
schema_version: 1
name: netval
dataset:
  frames: 3200
  seed: 2024
  splits: {train: 0.8, validation: 0.1, test: 0.1}
camera:
  preset: custom
  width: 640
  height: 400
  focal_length_mm: 17.6
  pixel_pitch_um: 17.58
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
