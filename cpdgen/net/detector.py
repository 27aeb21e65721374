"""Detection network (DN): a small CenterNet-style single-object detector trained from scratch.

No COCO checkpoint (the paper's MobileDet) can be downloaded here, so the DN is designed for the task (one target
per image) and for the Edge TPU: only CONV_2D, DEPTHWISE_CONV_2D (fused ReLU) and one LOGISTIC in TFLite.

* Input: the full image letterboxed to 320x320 (scaled by 320 / max(W, H), centred, black padding; see
  :func:`cpdgen.net.data.letterbox`), 3 channels, float in [-1, 1].
* Backbone: stride 16 (320 -> 20x20 cells), a 3x3 stride-2 stem then depthwise-separable blocks (3x3 then 5x5
  depthwise kernels; receptive field ~350 px, larger than the largest target).
* Output: (20, 20, 5) after one sigmoid: channel 0 the centre heatmap, 1-2 the sub-cell offset of the centre
  (x, y, in cells), 3-4 the box width and height divided by 320. All outputs lie in [0, 1], which suits one int8
  scale for the whole output tensor.
* Host decoding (:func:`decode`): the heatmap's argmax cell, plus its offset, gives the centre; its size channels
  give the box; mapped back through the letterbox to image pixels.

Training loss (CenterNet): penalty-reduced focal loss on the heatmap against a Gaussian at the box centre, plus L1
on offset and size at the centre cell.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._tf import keras

__all__ = ["DN_INPUT", "DN_STRIDE", "build_detector", "decode", "detector_targets", "detector_loss"]

DN_INPUT = 320
DN_STRIDE = 16

#: (depthwise kernel, stride, output channels) of the blocks after the 16-channel stem.
_DN_BLOCKS = [(3, 2, 32), (3, 1, 32), (3, 2, 64), (3, 1, 64), (5, 2, 96), (5, 1, 96), (5, 1, 96), (5, 1, 128)]


def build_detector(input_size: int = DN_INPUT, width: float = 1.0) -> Any:
    """The DN as a Keras model: (B, S, S, 3) in [-1, 1] -> (B, S/16, S/16, 5) in [0, 1] (see module doc)."""
    if input_size % DN_STRIDE:
        raise ValueError(f"DN input size must be a multiple of {DN_STRIDE}, got {input_size}")
    K = keras()
    L = K.layers
    inp = K.Input((input_size, input_size, 3), name="image")
    x = L.Conv2D(int(16 * width), 3, strides=2, padding="same", use_bias=False, name="dn_stem")(inp)
    x = L.BatchNormalization(name="dn_stem_bn")(x)
    x = L.ReLU(6.0, name="dn_stem_relu")(x)
    for i, (k, s, c) in enumerate(_DN_BLOCKS):
        x = L.DepthwiseConv2D(k, strides=s, padding="same", use_bias=False, name=f"dn{i}_dw")(x)
        x = L.BatchNormalization(name=f"dn{i}_dw_bn")(x)
        x = L.ReLU(6.0, name=f"dn{i}_dw_relu")(x)
        x = L.Conv2D(int(c * width), 1, padding="same", use_bias=False, name=f"dn{i}_pw")(x)
        x = L.BatchNormalization(name=f"dn{i}_pw_bn")(x)
        x = L.ReLU(6.0, name=f"dn{i}_pw_relu")(x)
    x = L.Conv2D(64, 1, padding="same", activation="relu", name="dn_head1")(x)
    x = L.Conv2D(5, 1, padding="same", name="dn_head2", bias_initializer=K.initializers.Constant([-2.2, 0, 0, -2, -2]))(
        x
    )
    out = L.Activation("sigmoid", name="dn_out")(x)
    return K.Model(inp, out, name=f"dn_{input_size}")


def detector_targets(boxes_lb: np.ndarray, input_size: int = DN_INPUT) -> np.ndarray:
    """Training targets (B, G, G, 6) from boxes in letterboxed pixels (B, 4) xyxy.

    Channels: 0 Gaussian heatmap (peak 1 at the centre cell), 1-2 offset, 3-4 size / input_size, 5 the centre-cell
    indicator (where the offset and size losses apply).
    """
    g = input_size // DN_STRIDE
    b = np.asarray(boxes_lb, dtype=np.float64)
    out = np.zeros((len(b), g, g, 6), dtype=np.float32)
    yy, xx = np.mgrid[0:g, 0:g]
    for i, (x0, y0, x1, y1) in enumerate(b):
        cx, cy = (x0 + x1) / 2 / DN_STRIDE, (y0 + y1) / 2 / DN_STRIDE
        cx, cy = min(max(cx, 0.0), g - 1e-3), min(max(cy, 0.0), g - 1e-3)
        ix, iy = int(cx), int(cy)
        w, h = (x1 - x0) / DN_STRIDE, (y1 - y0) / DN_STRIDE
        sigma = max(0.5, min(w, h) / 6.0)
        out[i, ..., 0] = np.exp(-((xx - ix) ** 2 + (yy - iy) ** 2) / (2 * sigma**2))
        out[i, iy, ix, 0] = 1.0
        out[i, iy, ix, 1:3] = (cx - ix, cy - iy)
        out[i, iy, ix, 3:5] = ((x1 - x0) / input_size, (y1 - y0) / input_size)
        out[i, iy, ix, 5] = 1.0
    return out


def detector_loss(target: Any, pred: Any, size_weight: float = 5.0, offset_weight: float = 1.0) -> Any:
    """CenterNet loss (tensors): focal loss (alpha 2, beta 4) on channel 0 + weighted L1 on offset and size."""
    from ._tf import tf

    t = tf()
    hm_t, hm_p = target[..., 0], t.clip_by_value(pred[..., 0], 1e-4, 1 - 1e-4)
    pos = t.cast(target[..., 5] > 0.5, t.float32)
    pos_loss = -t.math.log(hm_p) * (1 - hm_p) ** 2 * pos
    neg_loss = -t.math.log(1 - hm_p) * hm_p**2 * (1 - hm_t) ** 4 * (1 - pos)
    n = t.maximum(t.reduce_sum(pos), 1.0)
    focal = (t.reduce_sum(pos_loss) + t.reduce_sum(neg_loss)) / n
    m = pos[..., None]
    off = t.reduce_sum(t.abs(pred[..., 1:3] - target[..., 1:3]) * m) / n
    size = t.reduce_sum(t.abs(pred[..., 3:5] - target[..., 3:5]) * m) / n
    return focal + offset_weight * off + size_weight * size


def decode(out: np.ndarray, input_size: int = DN_INPUT) -> np.ndarray:
    """Boxes (B, 4) xyxy in letterboxed pixels and scores from DN outputs (B, G, G, 5) (or (G, G, 5)).

    Returns:
        (B, 5): x0, y0, x1, y1, heatmap peak score.
    """
    o = np.asarray(out, dtype=np.float64)
    if o.ndim == 3:
        o = o[None]
    B, G, _, _ = o.shape
    flat = o[..., 0].reshape(B, -1)
    k = np.argmax(flat, axis=1)
    iy, ix = np.divmod(k, G)
    sel = o[np.arange(B), iy, ix]
    cx, cy = (ix + sel[:, 1]) * DN_STRIDE, (iy + sel[:, 2]) * DN_STRIDE
    w, h = sel[:, 3] * input_size, sel[:, 4] * input_size
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2, sel[:, 0]], axis=1)
