"""Pose from 2D-3D keypoint correspondences: EPnP inside RANSAC, then Levenberg-Marquardt refinement (OpenCV).

The camera is the dataset's (``camera.json``: K and the distortion coefficients, which both OpenCV calls use).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from cpdgen.conventions import speed_quat_from_rotation

__all__ = ["PnPResult", "solve_pose"]


@dataclass(frozen=True)
class PnPResult:
    q: np.ndarray  # (4,) q_vbs2tango, scalar first
    t: np.ndarray  # (3,) metres, camera frame
    inliers: np.ndarray  # (K,) bool
    ok: bool


def solve_pose(
    uv: np.ndarray,
    kp3d: np.ndarray,
    K: np.ndarray,
    dist: np.ndarray | None = None,
    reproj_px: float = 5.0,
    iterations: int = 100,
    confidence: float = 0.999,
    use: np.ndarray | None = None,
) -> PnPResult:
    """Estimate the target pose from keypoints.

    Args:
        uv: (K, 2) image keypoints, pixels.
        kp3d: (K, 3) body-frame keypoints, metres (posed for the frame's panel angles, or rest positions).
        K, dist: camera matrix (3, 3) and distortion coefficients.
        reproj_px: RANSAC inlier threshold, pixels.
        use: (K,) bool mask of the keypoints to use (default all).

    Returns:
        PnPResult; ``ok`` False when OpenCV failed (the pose is then identity at 1 m, scoring badly).
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    X = np.asarray(kp3d, dtype=np.float64).reshape(-1, 3)
    sel = np.ones(len(uv), bool) if use is None else np.asarray(use, bool)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    Xs, us = X[sel], uv[sel].reshape(-1, 1, 2)
    inl = np.zeros(len(uv), bool)
    ok, rvec, tvec, idx = cv2.solvePnPRansac(
        Xs,
        us,
        K,
        d,
        iterationsCount=iterations,
        reprojectionError=reproj_px,
        confidence=confidence,
        flags=cv2.SOLVEPNP_EPNP,
    )
    if not ok or idx is None or len(idx) < 4:
        ok, rvec, tvec = cv2.solvePnP(Xs, us, K, d, flags=cv2.SOLVEPNP_EPNP)
        idx = np.arange(len(Xs))[:, None]
    if not ok:
        return PnPResult(np.array([1.0, 0, 0, 0]), np.array([0.0, 0.0, 1.0]), inl, False)
    ii = np.asarray(idx).ravel()
    rvec, tvec = cv2.solvePnPRefineLM(Xs[ii], us[ii], K, d, rvec, tvec)
    inl[np.flatnonzero(sel)[ii]] = True
    R = cv2.Rodrigues(rvec)[0]
    return PnPResult(speed_quat_from_rotation(R), tvec.ravel().copy(), inl, True)
