"""Training loops of the DN and the RN (custom tf.function steps fed by numpy batches).

RN (paper section IV.A): Adam, mean absolute error on the normalised keypoints, learning rate rising linearly from
1e-4 to 3e-3 over the first ``warmup_epochs`` (10) epochs' steps, then cosine decay to 0 at the last step; the
paper's augmentations (:class:`cpdgen.net.data.Augment`). When a run has fewer than 2 x ``warmup_epochs`` epochs the
warm-up is shortened to a third of the run (logged) so the cosine phase still exists.

DN: Adam with the same warm-up + cosine shape (peak 2e-3, from 1e-4) on the CenterNet loss; the paper fine-tuned
a COCO MobileDet with momentum SGD, which has no equivalent here (trained from scratch).

BatchNorm momentum is set to ``bn_momentum`` (0.9; Keras' default 0.99) for the run: with a few hundred steps
instead of the paper's tens of thousands, the moving statistics (used at inference) would otherwise still be
mostly ImageNet's.

A wall-clock budget (``max_seconds``) shortens the run: after the first epoch the number of epochs is cut to what
fits, and the cosine schedule is re-planned over the new total, so a budgeted run still ends at a low rate.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ._tf import keras, tf
from .data import Augment, SplitData, dn_batch, rn_batch
from .detector import detector_loss, detector_targets

log = logging.getLogger(__name__)

__all__ = ["TrainConfig", "warmup_cosine", "train_regressor", "train_detector"]


@dataclass
class TrainConfig:
    """Knobs of one training run (defaults: the paper's RN schedule, batch size reduced for a CPU)."""

    epochs: int = 30
    batch_size: int = 16
    lr_start: float = 1e-4
    lr_peak: float = 3e-3
    warmup_epochs: float = 10.0
    seed: int = 0
    max_seconds: float | None = None
    bn_momentum: float | None = 0.9
    augment: Augment = field(default_factory=Augment)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def warmup_cosine(step: int, total: int, warmup: int, lr_start: float, lr_peak: float) -> float:
    """Learning rate at ``step`` (0-based): linear ``lr_start -> lr_peak`` over ``warmup`` steps, then
    ``lr_peak * (1 + cos(pi * p)) / 2`` with ``p`` going 0 -> 1 over the remaining steps."""
    if warmup > 0 and step < warmup:
        return lr_start + (lr_peak - lr_start) * step / warmup
    rest = max(total - warmup, 1)
    p = min(max(step - warmup, 0) / rest, 1.0)
    return 0.5 * lr_peak * (1.0 + math.cos(math.pi * p))


def _fit(
    model: Any,
    n: int,
    make_batch: Callable[[np.ndarray, np.random.Generator], tuple[np.ndarray, np.ndarray]],
    loss_fn: Callable[[Any, Any], Any],
    cfg: TrainConfig,
    name: str,
    val: Callable[[], float] | None = None,
) -> dict[str, Any]:
    t = tf()
    rng = np.random.default_rng(cfg.seed)
    steps_per_epoch = max(1, math.ceil(n / cfg.batch_size))
    epochs = int(cfg.epochs)
    wu_epochs = cfg.warmup_epochs if epochs >= 2 * cfg.warmup_epochs else epochs / 3.0
    if wu_epochs != cfg.warmup_epochs:
        log.info("%s: %d epochs < 2 x warm-up: warm-up shortened to %.2f epochs", name, epochs, wu_epochs)
    opt = keras().optimizers.Adam(learning_rate=cfg.lr_start)
    if cfg.bn_momentum is not None:  # short runs: let the BN moving statistics follow the new data
        for layer in model.layers:
            if isinstance(layer, keras().layers.BatchNormalization):
                layer.momentum = float(cfg.bn_momentum)

    @t.function(reduce_retracing=True)
    def step(x: Any, y: Any) -> Any:
        with t.GradientTape() as tape:
            pred = model(x, training=True)
            loss = loss_fn(y, pred)
        grads = tape.gradient(loss, model.trainable_variables)
        opt.apply_gradients(zip(grads, model.trainable_variables))
        return loss

    hist: dict[str, Any] = {"loss": [], "val": [], "epoch_seconds": [], "lr_end": []}
    t0 = time.perf_counter()
    gstep = 0
    ep = 0
    while ep < epochs:
        te = time.perf_counter()
        perm = rng.permutation(n)
        losses = []
        total = epochs * steps_per_epoch
        warm = int(round(wu_epochs * steps_per_epoch))
        for b in range(steps_per_epoch):
            idx = perm[b * cfg.batch_size : (b + 1) * cfg.batch_size]
            if len(idx) < 2:  # BatchNorm needs > 1 sample
                idx = np.concatenate([idx, perm[: 2 - len(idx)]])
            x, y = make_batch(idx, rng)
            lr = warmup_cosine(gstep, total, warm, cfg.lr_start, cfg.lr_peak)
            opt.learning_rate.assign(lr)
            losses.append(float(step(t.constant(x), t.constant(y))))
            gstep += 1
        dt = time.perf_counter() - te
        hist["loss"].append(float(np.mean(losses)))
        hist["epoch_seconds"].append(dt)
        hist["lr_end"].append(lr)
        if val is not None:
            hist["val"].append(float(val()))
        log.info(
            "%s epoch %d/%d loss %.5f%s lr %.2e %.1fs",
            name,
            ep + 1,
            epochs,
            hist["loss"][-1],
            f" val {hist['val'][-1]:.5f}" if val is not None else "",
            lr,
            dt,
        )
        ep += 1
        if cfg.max_seconds is not None and ep < epochs:
            spent = time.perf_counter() - t0
            per = spent / ep
            fit = max(ep, int((cfg.max_seconds) // max(per, 1e-9)))
            if fit < epochs:
                log.info("%s: %.0fs budget: %d of %d epochs, schedule re-planned", name, cfg.max_seconds, fit, epochs)
                epochs = fit
    hist["epochs_run"] = ep
    hist["steps"] = gstep
    hist["seconds"] = time.perf_counter() - t0
    hist["steps_per_epoch"] = steps_per_epoch
    return hist


def mae(y: Any, p: Any) -> Any:
    """Mean absolute error (the paper's RN loss)."""
    t = tf()
    return t.reduce_mean(t.abs(y - p))


def train_regressor(
    model: Any,
    data: SplitData,
    cfg: TrainConfig,
    input_size: int,
    val_data: SplitData | None = None,
) -> dict[str, Any]:
    """Train the RN on ground-truth ROIs with augmentation; validation MAE (no augmentation) per epoch."""
    aug = cfg.augment

    def make(idx: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        x, y, _ = rn_batch(data, idx, input_size, rng, aug)
        return x, y

    val = None
    if val_data is not None and len(val_data):
        vx, vy, _ = rn_batch(val_data, np.arange(len(val_data)), input_size)

        def val() -> float:
            p = model.predict_on_batch(vx) if len(vx) <= 64 else model.predict(vx, batch_size=32, verbose=0)
            return float(np.mean(np.abs(p - vy)))

    return _fit(model, len(data), make, mae, cfg, "RN", val)


def train_detector(model: Any, data: SplitData, cfg: TrainConfig, input_size: int) -> dict[str, Any]:
    """Train the DN (CenterNet loss) on letterboxed full images with flips / scale / shift / photometric jitter."""
    aug = cfg.augment

    def make(idx: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        x, boxes, _ = dn_batch(data, idx, input_size, rng, aug)
        return x, detector_targets(boxes, input_size)

    return _fit(model, len(data), make, detector_loss, cfg, "DN")
