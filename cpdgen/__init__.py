"""cpdgen: photorealistic synthetic datasets for monocular spacecraft pose estimation (after Lotti et al., CPD).

``import cpdgen`` is light: it imports no renderer and has no side effects. The pure core (config, sampling,
camera, labels, post-processing) is numpy/scipy/OpenCV; renderers live behind :mod:`cpdgen.backends`.
"""

from __future__ import annotations

import logging

__version__ = "0.1.0"
__all__ = ["__version__"]

logging.getLogger(__name__).addHandler(logging.NullHandler())
