# Lab-like: a single bright lamp near the camera, black background, no sun, no Earth.
schema_version: 1
name: lab
description: Lab mock-up lit by one bright lamp against a black background
earth: false
sun: false
clouds: false
lamp: {position_cam_m: [3.0, -3.0, 0.0], power_w: 200000.0, radius_m: 0.05}
