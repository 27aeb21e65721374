# Low Earth orbit: the Earth (Blue Marble + ETOPO1) of true radius at the configured altitude, a cloud shell,
# an atmosphere shell with exponential density, a 5778 K sun, black space.
schema_version: 1
name: earth_orbit
description: Target in low Earth orbit with the Earth, clouds and atmosphere
earth: true
clouds: true
cloud_altitude_km: 10.0
atmosphere: {thickness_km: 60.0, scale_height_km: 8.0, density: 1.0, layers: 4, limb_strength: 1.0}
