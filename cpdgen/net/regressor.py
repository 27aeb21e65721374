"""Regression network (RN): EfficientNet-Lite backbone + the paper's Table 1 head, normalised keypoints out.

Head (Table 1, exactly):

== ========= ========== ================= ======= =========
#  type      activation kernel            padding filters
== ========= ========== ================= ======= =========
1  standard  ReLU       1                 valid   128
2  separable ReLU       3                 same    128
3  standard  --         1                 valid   2K
4  standard  --         remaining map     valid   2K
== ========= ========== ================= ======= =========

The last convolution's kernel equals the feature map left by the backbone (ceil(S/32): 7 for 224, 8 for 240,
9 for 260/280, 10 for 300), so its output is 1x1x2K, reshaped to (2K,) = (u0, v0, u1, v1, ...): keypoint
coordinates in the ROI crop divided by the crop side (in [0, 1] inside the crop). Its bias starts at 0.5 (the
crop centre).
"""

from __future__ import annotations

import logging
from typing import Any

from ._tf import keras
from .efficientnet_lite import VARIANTS, build_backbone

log = logging.getLogger(__name__)

__all__ = ["build_regressor", "head_kernel"]


def head_kernel(input_size: int) -> int:
    """Side of the backbone's last feature map (stride 32, 'same' padding) = the last head conv's kernel."""
    s = input_size
    for _ in range(5):
        s = -(-s // 2)
    return s


def build_regressor(
    variant: str = "lite0",
    n_keypoints: int = 16,
    input_size: int | None = None,
    weights: str | None = "imagenet",
) -> tuple[Any, dict[str, Any]]:
    """Build the RN.

    Args:
        variant: 'lite0'..'lite4'.
        n_keypoints: K.
        input_size: square input side (default: the variant's Table 5 size).
        weights: 'imagenet' (load the registry weights where a package exists, else fall back to scratch with a
            log line), or None (random initialisation).

    Returns:
        (model, info): the Keras model (input (B, S, S, 3) float in [-1, 1], output (B, 2K)), and an info dict with
        ``variant``, ``input_size``, ``n_keypoints``, ``pretrained`` (bool) and ``weights_report``.
    """
    K = keras()
    L = K.layers
    size = int(input_size or VARIANTS[variant].input_size)
    backbone = build_backbone(variant, size)
    info: dict[str, Any] = {"variant": variant, "input_size": size, "n_keypoints": n_keypoints, "pretrained": False}
    if weights == "imagenet":
        from .weights import load_imagenet_weights, pretrained_path

        if pretrained_path(variant) is not None:
            info["weights_report"] = load_imagenet_weights(backbone, variant)
            info["pretrained"] = True
        else:
            log.info("no ImageNet weights package for %s: training from scratch", variant)
    elif weights is not None:
        raise ValueError(f"weights must be 'imagenet' or None, got {weights!r}")
    k = head_kernel(size)
    x = backbone.output
    x = L.Conv2D(128, 1, padding="valid", activation="relu", name="head1_conv")(x)
    x = L.SeparableConv2D(128, 3, padding="same", activation="relu", name="head2_sepconv")(x)
    x = L.Conv2D(2 * n_keypoints, 1, padding="valid", name="head3_conv")(x)
    # bias 0.5: outputs start at the crop centre (the normalised labels' middle) instead of its corner, which saves
    # the first few hundred steps of a run; the weights keep Keras' default initialisation
    x = L.Conv2D(2 * n_keypoints, k, padding="valid", name="head4_conv", bias_initializer=K.initializers.Constant(0.5))(
        x
    )
    out = L.Reshape((2 * n_keypoints,), name="keypoints")(x)
    model = K.Model(backbone.input, out, name=f"rn_{variant}_{size}")
    return model, info
