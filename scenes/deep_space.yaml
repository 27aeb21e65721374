# Deep space: sun lamp and black background, no Earth.
schema_version: 1
name: deep_space
description: Target against black space, lit by the sun alone
earth: false
clouds: false
