# A SPEED-like dataset: the Tango-like target in SLAB's keypoint frame, SPEED's camera and split sizes, the
# SPEED layout (train.json / test.json, images/<split>/), so SPEED training code reads it unchanged.
schema_version: 1
name: speed-like
dataset:
  frames: 14998
  seed: 2019
  splits: {train: 12000, test: 2998}
camera:
  preset: speed
target:
  asset: tango
pose:
  # Tango is ~1 m across: SPEED's ranges are shorter than CPD's.
  distance: {mean_m: 8.0, sigma_m: 4.0, min_m: 4.5, max_m: 30.0}
  offset: {sigma_frac: [0.15, 0.15], constraint: keypoints, margin_px: 8}
illumination:
  sun_target_camera_deg: [0.0, 100.0]
  sun_target_earth_deg: [20.0, 180.0]
scene: {name: earth_orbit}
earth:
  altitude_km: 700.0
output: {layout: speed, image_format: jpg}
