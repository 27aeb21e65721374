"""`cpdgen verify`: geometric checks of every label of a dataset, independent of how it was made.

Checks, per frame (F) or per dataset (D):

* ``format`` (F): split files parse; entries have exactly the layout's keys; file names follow ``img%06d``;
  quaternions are unit; positions are finite and in front of the camera; every split frame has a metadata line.
* ``labels_agree`` (F): the split files' pose equals the metadata's.
* ``keypoints`` (F): keypoints re-projected from the written pose, ``camera.json`` and ``models/keypoints.json``
  equal the written ``keypoints_px`` (and the keypoint box) to ``tol_px``.
* ``pnp`` (F): EPnP + Levenberg-Marquardt (OpenCV, with ``camera.json``'s distortion) on the ground-truth keypoints
  recovers the labelled pose with SPEC2021 score 0.
* ``silhouette`` (F, rendered frames): IoU of the mesh projected with the labels and the mask image on disk.
* ``origin_in_mask`` (F, rendered): the body origin projects inside the (1-px dilated) mask when in frame.
* ``distance_ks``, ``attitude_uniform`` (D): the pose distribution matches the config (KS test of the ranges
  against the truncated normal; chi-square of the body z axis over equal-area bins; KS of the rotation angle).
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .assets import load_asset
from .camera import CameraModel
from .config import Config
from .conventions import rotation_from_speed_quat, speed_quat_from_rotation
from .labels import SPEED_SPLITS, DatasetLayout
from .metrics import pose_errors, spec_score
from .pipeline import load_dataset_config

__all__ = ["CheckResult", "VerifyReport", "verify_dataset"]

log = logging.getLogger(__name__)


@dataclass
class CheckResult:
    """One check over the dataset: how many frames it ran on, which failed, and a figure."""

    name: str
    checked: int = 0
    failed: list[str] = field(default_factory=list)
    value: float | None = None
    detail: str = ""
    skipped: str = ""

    @property
    def ok(self) -> bool:
        return not self.failed

    def fail(self, frame: str, why: str) -> None:
        self.failed.append(f"{frame}: {why}")


@dataclass
class VerifyReport:
    checks: dict[str, CheckResult]
    frames: int

    @property
    def ok(self) -> bool:
        return all(c.ok for c in self.checks.values())

    def to_dict(self) -> dict[str, Any]:
        return {
            "ok": self.ok,
            "frames": self.frames,
            "checks": {
                n: {
                    "ok": c.ok,
                    "checked": c.checked,
                    "failed": len(c.failed),
                    "examples": c.failed[:20],
                    "value": c.value,
                    "detail": c.detail,
                    "skipped": c.skipped,
                }
                for n, c in self.checks.items()
            },
        }

    def table(self) -> str:
        rows = [f"{'check':<18} {'result':<7} {'checked':>8} {'failed':>7}  detail"]
        for n, c in self.checks.items():
            res = "skipped" if c.skipped and not c.checked else ("ok" if c.ok else "FAIL")
            det = c.skipped if c.skipped and not c.checked else c.detail
            rows.append(f"{n:<18} {res:<7} {c.checked:>8} {len(c.failed):>7}  {det}")
            rows += [f"    {x}" for x in c.failed[:5]]
        rows.append(f"{'verify':<18} {'ok' if self.ok else 'FAIL'}")
        return "\n".join(rows)


def _read_json(path: Path, res: CheckResult) -> Any:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        res.fail(str(path), "missing")
    except json.JSONDecodeError as exc:
        res.fail(str(path), f"not valid JSON: {exc}")
    return None


def verify_dataset(
    root: str | Path,
    tol_px: float = 1e-6,
    min_iou: float = 0.9,
    min_p: float = 1e-3,
    mask_reader: Callable[[Path], np.ndarray | None] | None = None,
) -> VerifyReport:
    """Run every check on a dataset folder. See the module docstring."""
    root = Path(root)
    cfg: Config = load_dataset_config(root)
    layout = DatasetLayout.from_config(root, cfg)
    names = [
        "format",
        "labels_agree",
        "keypoints",
        "pnp",
        "silhouette",
        "origin_in_mask",
        "distance_ks",
        "attitude_uniform",
    ]
    checks = {n: CheckResult(n) for n in names}
    fmt = checks["format"]
    cam_json = _read_json(layout.camera_json, fmt)
    kp_json = _read_json(layout.models_dir / "keypoints.json", fmt)
    if cam_json is None or kp_json is None:
        return VerifyReport(checks, 0)
    camera = CameraModel.from_camera_json(cam_json)
    asset = load_asset(cfg.target.asset)
    kp_rest = np.array([k["xyz_m"] for k in kp_json["keypoints"]], dtype=np.float64)
    if kp_rest.shape != asset.keypoints_rest.shape or not np.array_equal(kp_rest, asset.keypoints_rest):
        fmt.fail("models/keypoints.json", "keypoints differ from the asset's")
    qk, rk = layout.pose_keys
    split_names = list(cfg.dataset.split_sizes())
    if layout.layout == "speed":
        split_names += [s for s in SPEED_SPLITS if s not in split_names]
    labels: dict[str, dict[str, Any]] = {}
    for split in split_names:
        entries = _read_json(layout.split_json(split), fmt)
        if entries is None:
            continue
        if not isinstance(entries, list):
            fmt.fail(str(layout.split_json(split)), "expected a JSON list")
            continue
        for e in entries:
            fmt.checked += 1
            name = e.get("filename", "?") if isinstance(e, dict) else "?"
            if not isinstance(e, dict) or set(e) != {"filename", qk, rk}:
                fmt.fail(f"{split}/{name}", f"expected exactly the keys filename, {qk}, {rk}")
                continue
            q, r = np.asarray(e[qk], dtype=float), np.asarray(e[rk], dtype=float)
            if q.shape != (4,) or abs(np.linalg.norm(q) - 1) > 1e-9:
                fmt.fail(f"{split}/{name}", f"quaternion {e[qk]} is not a unit 4-vector")
            elif r.shape != (3,) or not np.all(np.isfinite(r)) or r[2] <= 0:
                fmt.fail(f"{split}/{name}", f"position {e[rk]} is not finite and in front of the camera")
            stem = Path(name).stem
            if not (stem.startswith("img") and stem[3:].isdigit() and len(stem) == 9):
                fmt.fail(f"{split}/{name}", "file name does not follow img%06d")
            labels[name] = {**e, "split": split}
    records = []
    try:
        with open(layout.metadata) as f:
            records = [json.loads(line) for line in f if line.strip()]
    except FileNotFoundError:
        fmt.fail(str(layout.metadata), "missing")
    by_name = {r["filename"]: r for r in records}
    for name in labels:
        if name not in by_name:
            fmt.fail(name, "no metadata line")

    read_mask = mask_reader or (lambda p: cv2.imread(str(p), cv2.IMREAD_UNCHANGED) if p.is_file() else None)
    meshes = None
    K, dist = camera.K, camera.dist
    for rec in records:
        name = rec["filename"]
        lab = labels.get(name)
        q_rec, r_rec = np.asarray(rec["q_vbs2tango"]), np.asarray(rec["r_Vo2To_vbs_true"])
        agree = checks["labels_agree"]
        if lab is not None:
            agree.checked += 1
            if lab[qk] != rec["q_vbs2tango"] or lab[rk] != rec["r_Vo2To_vbs_true"] or lab["split"] != rec["split"]:
                agree.fail(name, "split-file pose or split differs from the metadata")
            q, r = np.asarray(lab[qk]), np.asarray(lab[rk])
        else:
            q, r = q_rec, r_rec
        R = rotation_from_speed_quat(q)
        angles = np.array([rec["panel_angles_rad"][p.name] for p in asset.hinged_parts])
        kp_body = asset.keypoints_posed(angles) if angles.size else asset.keypoints_rest
        uv = camera.project(kp_body, R, r)
        kc = checks["keypoints"]
        kc.checked += 1
        uv_rec = np.asarray(rec["keypoints_px"])
        err = float(np.abs(uv - uv_rec).max())
        kc.value = max(kc.value or 0.0, err)
        if err > tol_px:
            kc.fail(name, f"re-projected keypoints differ from the labels by {err:.3g} px")
        box = [*uv_rec.min(axis=0).tolist(), *uv_rec.max(axis=0).tolist()]
        if rec["bbox_keypoints_xyxy"] != box:
            kc.fail(name, "keypoint box is not the tight box of the keypoints")
        # PnP on ground truth keypoints
        pc = checks["pnp"]
        ok, rvec, tvec = cv2.solvePnP(kp_body, uv_rec.reshape(-1, 1, 2), K, dist, flags=cv2.SOLVEPNP_EPNP)
        if ok:
            rvec, tvec = cv2.solvePnPRefineLM(kp_body, uv_rec.reshape(-1, 1, 2), K, dist, rvec, tvec)
            q_est = speed_quat_from_rotation(cv2.Rodrigues(rvec)[0])
            s = spec_score(pose_errors(q_est, tvec.ravel(), q, r), "spec2021")
        else:
            s = float("inf")
        pc.checked += 1
        pc.value = max(pc.value or 0.0, s)
        if s > 0:
            pc.fail(name, f"EPnP+LM on the ground-truth keypoints gives SPEC2021 {s:.3g}, expected 0")
        # pixels
        mask_path = layout.mask_path(rec["split"], name)
        mask = read_mask(mask_path)
        if mask is None:
            continue
        if meshes is None:
            from .mesh import load_part_meshes

            meshes = load_part_meshes(asset)
        from .mesh import silhouette_mask

        m = mask > 0 if mask.ndim == 2 else mask[..., 0] > 0
        sil = silhouette_mask(asset, meshes, angles, R, r, K, camera.width, camera.height, dist)
        union = np.logical_or(m, sil).sum()
        iou = float(np.logical_and(m, sil).sum() / union) if union else 1.0
        sc = checks["silhouette"]
        sc.checked += 1
        sc.value = iou if sc.value is None else min(sc.value, iou)
        if iou < min_iou:
            sc.fail(name, f"mask IoU with the mesh projected from the labels is {iou:.3f} < {min_iou}")
        o = camera.project_cam(r[None])[0]
        oc = checks["origin_in_mask"]
        if camera.in_frame(o[None])[0]:
            oc.checked += 1
            j, i = int(round(o[0])), int(round(o[1]))
            win = m[max(0, i - 1) : i + 2, max(0, j - 1) : j + 2]
            if not win.any():
                oc.fail(name, f"body origin projects to ({o[0]:.1f}, {o[1]:.1f}), outside the target mask")
    for n, why in (("silhouette", "no masks on disk (labels-only dataset)"), ("origin_in_mask", "no masks on disk")):
        if not checks[n].checked:
            checks[n].skipped = why
    checks["keypoints"].detail = f"max error {checks['keypoints'].value or 0:.2g} px"
    checks["pnp"].detail = f"worst SPEC2021 {checks['pnp'].value or 0:.2g}"
    if checks["silhouette"].checked:
        checks["silhouette"].detail = f"min IoU {checks['silhouette'].value:.3f} (threshold {min_iou})"
    _distribution_checks(cfg, records, checks, min_p)
    return VerifyReport(checks, len(records))


def _distribution_checks(
    cfg: Config, records: list[dict[str, Any]], checks: dict[str, CheckResult], min_p: float
) -> None:
    from scipy import stats

    dk, au = checks["distance_ks"], checks["attitude_uniform"]
    if len(records) < 8:
        dk.skipped = au.skipped = f"{len(records)} frames: too few for a distribution test"
        return
    d = np.array([r["distance_m"] for r in records])
    pd = cfg.pose.distance
    a, b = (pd.min_m - pd.mean_m) / pd.sigma_m, (pd.max_m - pd.mean_m) / pd.sigma_m
    res = stats.kstest(d, stats.truncnorm(a, b, loc=pd.mean_m, scale=pd.sigma_m).cdf)
    dk.checked, dk.value = len(d), float(res.pvalue)
    dk.detail = (
        f"KS D={res.statistic:.3f}, p={res.pvalue:.3g} against N({pd.mean_m}, {pd.sigma_m}) in [{pd.min_m}, {pd.max_m}]"
    )
    if res.pvalue < min_p:
        dk.fail("dataset", f"distances do not follow the configured truncated normal (p={res.pvalue:.3g})")
    R = rotation_from_speed_quat(np.array([r["q_vbs2tango"] for r in records]))
    w = np.linalg.norm(_rotvecs(R), axis=1)
    ks = stats.kstest(w, lambda x: (x - np.sin(x)) / np.pi)
    z = R[:, :, 2]  # body z axis in the camera frame
    nb = 4 if len(records) < 400 else 8
    bands = np.clip(((z[:, 2] + 1) / 2 * nb).astype(int), 0, nb - 1)
    chi = stats.chisquare(np.bincount(bands, minlength=nb))
    au.checked = len(records)
    au.value = float(min(ks.pvalue, chi.pvalue))
    au.detail = f"rotation angle KS p={ks.pvalue:.3g}; body-z band chi-square p={chi.pvalue:.3g}"
    if au.value < min_p:
        au.fail("dataset", f"attitudes are not uniform on SO(3) (p={au.value:.3g})")


def _rotvecs(R: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors of (N, 3, 3) rotations."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_matrix(R).as_rotvec()
