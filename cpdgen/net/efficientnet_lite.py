"""EfficientNet-Lite backbones (lite0..lite4) in Keras, and parameter / MAC counts.

Lite differs from EfficientNet (Google's ``efficientnet_lite_builder.py``): no squeeze-and-excitation, ReLU6
everywhere, stem (32 filters) and head (1280 filters) not scaled, and the first and last stages' repeats not
scaled. Width/depth coefficients and input sizes (the paper's Table 5):

===== ====== ====== =====
model width  depth  input
===== ====== ====== =====
lite0 1.0    1.0    224
lite1 1.0    1.1    240
lite2 1.1    1.2    260
lite3 1.2    1.4    280
lite4 1.4    1.8    300
===== ====== ====== =====

Every convolution uses Keras ``padding='same'`` (TF's asymmetric padding for stride 2, the one the official
checkpoints were trained with): TFLite then needs no explicit PAD ops. BatchNorm uses eps 1e-3 as the checkpoints.
Layer names are fixed (``stem_conv``, ``block07_dwconv`` ...) so :mod:`cpdgen.net.weights` can map the ImageNet
weights onto them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ._tf import keras

__all__ = ["VARIANTS", "LiteParams", "build_backbone", "count_params", "count_macs", "round_filters"]


@dataclass(frozen=True)
class LiteParams:
    width: float
    depth: float
    input_size: int
    dropout: float


VARIANTS: dict[str, LiteParams] = {
    "lite0": LiteParams(1.0, 1.0, 224, 0.2),
    "lite1": LiteParams(1.0, 1.1, 240, 0.2),
    "lite2": LiteParams(1.1, 1.2, 260, 0.3),
    "lite3": LiteParams(1.2, 1.4, 280, 0.3),
    "lite4": LiteParams(1.4, 1.8, 300, 0.3),
}

#: (repeats, kernel, stride, expand ratio, in filters, out filters) of EfficientNet-B0's stages.
_BLOCKS = [
    (1, 3, 1, 1, 32, 16),
    (2, 3, 2, 6, 16, 24),
    (2, 5, 2, 6, 24, 40),
    (3, 3, 2, 6, 40, 80),
    (3, 5, 1, 6, 80, 112),
    (4, 5, 2, 6, 112, 192),
    (1, 3, 1, 6, 192, 320),
]


def round_filters(filters: int, width: float, divisor: int = 8) -> int:
    """Channel count scaled by ``width`` and rounded to a multiple of ``divisor`` (never more than 10% down)."""
    f = filters * width
    new = max(divisor, int(f + divisor / 2) // divisor * divisor)
    if new < 0.9 * f:
        new += divisor
    return int(new)


def _round_repeats(repeats: int, depth: float) -> int:
    return int(math.ceil(depth * repeats))


def build_backbone(variant: str, input_size: int | None = None, channels: int = 3) -> Any:
    """EfficientNet-Lite feature extractor (no classifier).

    Args:
        variant: 'lite0'..'lite4'.
        input_size: square input side in pixels (default: the variant's, Table 5).
        channels: input channels (3 for the ImageNet weights).

    Returns:
        A Keras model: input (B, S, S, channels) float in [-1, 1] ((x - 127.5) / 127.5), output
        (B, ceil(S/32), ceil(S/32), 1280) after the 1x1 head convolution, BN and ReLU6.
    """
    K = keras()
    L = K.layers
    p = VARIANTS[variant]
    size = input_size or p.input_size
    inp = K.Input((size, size, channels), name="image")
    x = L.Conv2D(32, 3, strides=2, padding="same", use_bias=False, name="stem_conv")(inp)
    x = L.BatchNormalization(epsilon=1e-3, name="stem_bn")(x)
    x = L.ReLU(6.0, name="stem_relu")(x)
    idx = 0
    for s, (rep, k, stride, e, fin, fout) in enumerate(_BLOCKS):
        fin, fout = round_filters(fin, p.width), round_filters(fout, p.width)
        if s == 0:
            fin = 32  # the stem is fixed
        n = rep if s in (0, len(_BLOCKS) - 1) else _round_repeats(rep, p.depth)
        for r in range(n):
            name = f"block{idx:02d}"
            cin = fin if r == 0 else fout
            st = stride if r == 0 else 1
            y = x
            if e != 1:
                y = L.Conv2D(cin * e, 1, padding="same", use_bias=False, name=f"{name}_expand_conv")(y)
                y = L.BatchNormalization(epsilon=1e-3, name=f"{name}_expand_bn")(y)
                y = L.ReLU(6.0, name=f"{name}_expand_relu")(y)
            y = L.DepthwiseConv2D(k, strides=st, padding="same", use_bias=False, name=f"{name}_dwconv")(y)
            y = L.BatchNormalization(epsilon=1e-3, name=f"{name}_bn")(y)
            y = L.ReLU(6.0, name=f"{name}_relu")(y)
            y = L.Conv2D(fout, 1, padding="same", use_bias=False, name=f"{name}_project_conv")(y)
            y = L.BatchNormalization(epsilon=1e-3, name=f"{name}_project_bn")(y)
            if st == 1 and cin == fout:
                y = L.Add(name=f"{name}_add")([y, x])
            x = y
            idx += 1
    x = L.Conv2D(1280, 1, padding="same", use_bias=False, name="top_conv")(x)
    x = L.BatchNormalization(epsilon=1e-3, name="top_bn")(x)
    x = L.ReLU(6.0, name="top_relu")(x)
    return K.Model(inp, x, name=f"efficientnet_{variant}")


def count_params(model: Any) -> dict[str, int]:
    """Total / trainable parameter counts of a Keras model (BN moving statistics count as non-trainable)."""
    total = int(sum(int(w.shape.num_elements()) for w in model.weights))
    trainable = int(sum(int(w.shape.num_elements()) for w in model.trainable_weights))
    return {"total": total, "trainable": trainable}


def count_macs(model: Any) -> int:
    """Multiply-accumulates of one inference (batch 1) from the convolution and dense layers' shapes.

    Conv2D: H_out*W_out*kh*kw*C_in*C_out; DepthwiseConv2D: H_out*W_out*kh*kw*C; SeparableConv2D: both; Dense:
    C_in*C_out. BatchNorm, activations and additions are not counted (folded or negligible).
    """
    K = keras()
    L = K.layers
    macs = 0

    def walk(m: Any) -> None:
        nonlocal macs
        for layer in m.layers:
            if isinstance(layer, K.Model):
                walk(layer)
                continue
            if not hasattr(layer, "kernel_size") and not isinstance(layer, L.Dense):
                continue
            out = layer.output_shape
            if isinstance(layer, L.Dense):
                macs += int(layer.input_shape[-1]) * int(out[-1])
                continue
            ho, wo = int(out[1]), int(out[2])
            kh, kw = layer.kernel_size
            cin = int(layer.input_shape[-1])
            if isinstance(layer, L.SeparableConv2D):
                macs += ho * wo * kh * kw * cin + ho * wo * cin * int(out[-1])
            elif isinstance(layer, L.DepthwiseConv2D):
                macs += ho * wo * kh * kw * cin * int(getattr(layer, "depth_multiplier", 1))
            elif isinstance(layer, L.Conv2D):
                macs += ho * wo * kh * kw * cin * int(out[-1]) // int(getattr(layer, "groups", 1))

    walk(model)
    return int(macs)
