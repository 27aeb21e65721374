"""The reference pose pipeline of Lotti et al. (detection network, EfficientNet-Lite keypoint regression, EPnP +
RANSAC + LM), trained on a generated dataset to validate it, exported to full-integer int8 TFLite and checked for
Edge TPU compatibility.

Importing this package is cheap: TensorFlow, tf-keras and LiteRT are imported inside the functions that need them.
It raises ImportError naming the optional extra when they are not installed.
"""

from __future__ import annotations

import importlib.util

_REQUIRED = {"tensorflow": "tensorflow", "tf_keras": "tf-keras", "ai_edge_litert": "ai-edge-litert"}
_missing = [pkg for mod, pkg in _REQUIRED.items() if importlib.util.find_spec(mod) is None]
if _missing:
    raise ImportError(
        f"cpdgen.net needs {', '.join(_missing)}: install the network extra with pip install 'cpdgen[net]'"
    )

__all__ = ["EXTRA_HINT"]

EXTRA_HINT = "pip install 'cpdgen[net]'"
