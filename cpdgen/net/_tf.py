"""Lazy imports of TensorFlow and tf-keras (Keras 2 API, which TFLiteConverter.from_keras_model expects)."""

from __future__ import annotations

import os
import sys
from typing import Any


def tf() -> Any:
    """The ``tensorflow`` module, imported on first use with the legacy Keras and quiet C++ logs."""
    loaded = sys.modules.get("tensorflow")
    if loaded is not None:  # also keeps AutoGraph (losses call this inside tf.function) away from os.environ
        return loaded
    os.environ.setdefault("TF_USE_LEGACY_KERAS", "1")
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")
    import tensorflow

    return tensorflow


def keras() -> Any:
    """The ``tf_keras`` module (Keras 2)."""
    tf()
    import tf_keras

    return tf_keras


def set_threads(n: int | None) -> None:
    """Limit TensorFlow's intra/inter-op threads (must run before the first op; ignored afterwards)."""
    if not n:
        return
    t = tf()
    try:
        t.config.threading.set_intra_op_parallelism_threads(int(n))
        t.config.threading.set_inter_op_parallelism_threads(1)
    except RuntimeError:
        pass
