"""ESA SPEC pose scores (SPEC2019 and SPEC2021), implemented once and reused by `verify` and the pose network.

Per image, with quaternions scalar first (either sign) and positions in metres:

* ``e_q = 2 * arccos(min(1, |<q_est, q_gt>|))`` (radians),
* ``e_t = |t_gt - t_est| / |t_gt|`` (normalised position error), and the absolute error ``|t_gt - t_est|``.

SPEC2019's score is ``mean(e_q + e_t)``. SPEC2021 sets ``e_q`` to 0 below 0.169 degrees and ``e_t`` to 0 below
2.173e-3 (the lab's calibration precision) before averaging.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SPEC2021_ROT_THRESHOLD_DEG", "SPEC2021_TRANS_THRESHOLD", "PoseErrors", "pose_errors", "spec_score"]

SPEC2021_ROT_THRESHOLD_DEG = 0.169
SPEC2021_TRANS_THRESHOLD = 2.173e-3


@dataclass(frozen=True)
class PoseErrors:
    """Per-image errors (N,): ``e_q_rad``, ``e_t_norm`` (|dt|/|t|), ``e_t_m`` (|dt|, metres)."""

    e_q_rad: np.ndarray
    e_t_norm: np.ndarray
    e_t_m: np.ndarray

    @property
    def e_q_deg(self) -> np.ndarray:
        return np.degrees(self.e_q_rad)

    def summary(self) -> dict[str, float]:
        """Mean +- std of the paper's tables: e_q in degrees, e_t in metres, and both SPEC scores; plus medians
        (``spec2019_median``: of the per-image score e_q + e_t/|t|; ``e_q_deg_median``, ``e_t_m_median``) and the
        fraction of images with e_q below 10 degrees (``e_q_below_10deg``), which outliers do not dominate."""
        per_image = self.e_q_rad + self.e_t_norm
        return {
            "spec2019": float(np.mean(per_image)),
            "spec2021": spec_score(self, "spec2021"),
            "e_q_deg_mean": float(np.mean(self.e_q_deg)),
            "e_q_deg_std": float(np.std(self.e_q_deg)),
            "e_t_m_mean": float(np.mean(self.e_t_m)),
            "e_t_m_std": float(np.std(self.e_t_m)),
            "spec2019_median": float(np.median(per_image)),
            "e_q_deg_median": float(np.median(self.e_q_deg)),
            "e_t_m_median": float(np.median(self.e_t_m)),
            "e_q_below_10deg": float(np.mean(self.e_q_deg < 10.0)),
            "n": int(self.e_q_rad.size),
        }


def pose_errors(q_est: np.ndarray, t_est: np.ndarray, q_gt: np.ndarray, t_gt: np.ndarray) -> PoseErrors:
    """Errors of estimated poses against ground truth.

    Args:
        q_est, q_gt: (N, 4) or (4,) quaternions, scalar first (normalised here; sign-agnostic).
        t_est, t_gt: (N, 3) or (3,) positions (camera to body origin, camera frame), metres.
    """
    qe = np.atleast_2d(np.asarray(q_est, dtype=np.float64))
    qg = np.atleast_2d(np.asarray(q_gt, dtype=np.float64))
    qe = qe / np.linalg.norm(qe, axis=1, keepdims=True)
    qg = qg / np.linalg.norm(qg, axis=1, keepdims=True)
    dot = np.minimum(1.0, np.abs(np.sum(qe * qg, axis=1)))
    e_q = 2.0 * np.arccos(dot)
    te = np.atleast_2d(np.asarray(t_est, dtype=np.float64))
    tg = np.atleast_2d(np.asarray(t_gt, dtype=np.float64))
    e_t = np.linalg.norm(tg - te, axis=1)
    return PoseErrors(e_q, e_t / np.linalg.norm(tg, axis=1), e_t)


def spec_score(errors: PoseErrors, kind: str = "spec2021") -> float:
    """Mean SPEC score: ``kind`` is ``"spec2019"`` (no thresholds) or ``"spec2021"`` (lab-precision thresholds)."""
    e_q, e_t = errors.e_q_rad.copy(), errors.e_t_norm.copy()
    if kind == "spec2021":
        e_q[np.degrees(e_q) < SPEC2021_ROT_THRESHOLD_DEG] = 0.0
        e_t[e_t < SPEC2021_TRANS_THRESHOLD] = 0.0
    elif kind != "spec2019":
        raise ValueError(f"kind must be 'spec2019' or 'spec2021', got {kind!r}")
    return float(np.mean(e_q + e_t))
