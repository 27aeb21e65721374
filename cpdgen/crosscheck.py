"""Cross-check a rendered dataset against a second renderer (Mitsuba): masks, centroids, keypoints, radiance.

Two independent renderers that agree on every label-relevant convention (camera axes, intrinsics, pixel centres,
pose, hinge angles, Earth orientation) produce the same part masks of the same frame; a convention bug in either
shows up as a shifted, flipped or rotated mask. :func:`crosscheck` re-renders chosen frames of an existing
dataset (normally rendered by Blender) with Mitsuba from the frame records alone (``<root>/render/records/``,
through :func:`cpdgen.labels.frame_spec`, exactly as the pipeline built the Blender spec), reads the kept Blender
EXRs (``<root>/render/exr/``) and compares:

* per-part and whole-target mask IoU (exact first-hit ids in both renderers), and Earth mask IoU (the solid Earth
  is labelled from the exact ray-sphere test in both backends, so this checks the Earth's pose, not a renderer);
* centroid offset of the target (and of each part) between the two masks, pixels;
* keypoints: the fraction of the record's in-frame keypoints that fall inside each renderer's target mask
  dilated by ``keypoint_dilate_px`` (reported), and the fraction on which the two renders agree (judged);
* mean radiance ratio Mitsuba / Blender (Rec.709 luminance) over the pixels both call target, and Earth.

It writes ``crosscheck.json`` and one PNG per frame (Blender | Mitsuba | mask difference) into ``out_dir`` and
returns the same report with ``passed`` against :data:`DEFAULT_THRESHOLDS` (override any key with
``thresholds``). See ``docs/crosscheck.md``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .frame import BACKGROUND_PART, EARTH_PART, RenderResult

__all__ = ["DEFAULT_THRESHOLDS", "compare_renders", "crosscheck", "difference_image", "side_by_side"]

log = logging.getLogger(__name__)

#: Pass/fail thresholds. ``None`` disables a check (the value is still reported).
DEFAULT_THRESHOLDS: dict[str, Any] = {
    # whole-target mask IoU, and per-part IoU for parts covering >= min_part_pixels in either render
    "mask_iou_min": 0.98,
    "part_iou_min": 0.98,
    "min_part_pixels": 200,
    # Earth mask IoU when the Earth covers >= min_part_pixels in either render
    "earth_iou_min": 0.98,
    # offset of the target's mask centroid between the renders, pixels
    "centroid_px_max": 0.5,
    # fraction of in-frame keypoints on which the renders agree (inside both target masks dilated by
    # keypoint_dilate_px, or outside both); each renderer's own fraction inside is reported
    "keypoint_fraction_min": 0.95,
    "keypoint_dilate_px": 2,
    # Mitsuba / Blender mean luminance over common target (Earth) pixels: [low, high] or None (reported only)
    "radiance_ratio_target": None,
    "radiance_ratio_earth": None,
}

_LUMA = np.array([0.2126, 0.7152, 0.0722], dtype=np.float64)


# ------------------------------------------------------------------------------------------------ metrics
def _iou(a: np.ndarray, b: np.ndarray) -> float | None:
    union = int(np.count_nonzero(a | b))
    return None if union == 0 else float(np.count_nonzero(a & b)) / union


def _centroid(m: np.ndarray) -> np.ndarray | None:
    """(u, v) mean pixel-centre coordinates of a mask (OpenCV convention: pixel (i, j) centre at (j, i))."""
    v, u = np.nonzero(m)
    if u.size == 0:
        return None
    return np.array([u.mean(), v.mean()])


def _offset(a: np.ndarray, b: np.ndarray) -> float | None:
    ca, cb = _centroid(a), _centroid(b)
    return None if ca is None or cb is None else float(np.linalg.norm(cb - ca))


def _target(part: np.ndarray) -> np.ndarray:
    return (part != BACKGROUND_PART) & (part != EARTH_PART)


def keypoint_fraction(mask: np.ndarray, keypoints_px: np.ndarray, in_frame: np.ndarray, dilate_px: int) -> float | None:
    """Fraction of the in-frame keypoints whose nearest pixel lies in ``mask`` dilated by ``dilate_px``.

    Args:
        mask: (H, W) bool.
        keypoints_px: (N, 2) ``(u, v)`` pixels, OpenCV convention.
        in_frame: (N,) bool, the record's ``keypoints_in_frame``.
        dilate_px: dilation radius, pixels (square structuring element of side ``2 r + 1``).

    Returns:
        the fraction, or None when no keypoint is in frame.
    """
    kp = np.asarray(keypoints_px, dtype=np.float64).reshape(-1, 2)
    sel = np.asarray(in_frame, dtype=bool).reshape(-1) & np.isfinite(kp).all(axis=1)
    if not sel.any():
        return None
    m = mask.astype(np.uint8)
    if dilate_px > 0:
        m = cv2.dilate(m, np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8))
    h, w = m.shape
    j = np.clip(np.rint(kp[sel, 0]).astype(np.int64), 0, w - 1)
    i = np.clip(np.rint(kp[sel, 1]).astype(np.int64), 0, h - 1)
    return float(m[i, j].astype(bool).mean())


def keypoint_agreement(
    mask_a: np.ndarray, mask_b: np.ndarray, keypoints_px: np.ndarray, in_frame: np.ndarray, dilate_px: int
) -> float | None:
    """Fraction of the in-frame keypoints that are inside both dilated masks or outside both (None: none in frame)."""
    kp = np.asarray(keypoints_px, dtype=np.float64).reshape(-1, 2)
    sel = np.asarray(in_frame, dtype=bool).reshape(-1) & np.isfinite(kp).all(axis=1)
    if not sel.any():
        return None
    k = np.ones((2 * dilate_px + 1, 2 * dilate_px + 1), np.uint8)
    inside = []
    for m in (mask_a, mask_b):
        md = cv2.dilate(m.astype(np.uint8), k) if dilate_px > 0 else m.astype(np.uint8)
        h, w = md.shape
        j = np.clip(np.rint(kp[sel, 0]).astype(np.int64), 0, w - 1)
        i = np.clip(np.rint(kp[sel, 1]).astype(np.int64), 0, h - 1)
        inside.append(md[i, j].astype(bool))
    return float((inside[0] == inside[1]).mean())


def _mean_luma(color: np.ndarray, m: np.ndarray) -> float | None:
    """Mean Rec.709 luminance of linear ``color`` (H, W, 3) over mask ``m`` (H, W), or None when empty."""
    if not m.any():
        return None
    return float((np.asarray(color[m], dtype=np.float64) @ _LUMA).mean())


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None or b <= 0 or not math.isfinite(a) or not math.isfinite(b):
        return None
    return a / b


def compare_renders(
    ref: RenderResult,
    test: RenderResult,
    keypoints_px: np.ndarray | None = None,
    keypoints_in_frame: np.ndarray | None = None,
    thresholds: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Metrics and pass/fail of one frame rendered by two backends.

    Args:
        ref: the dataset's render (Blender), ``part_index`` (H, W) uint8, ``color`` (H, W, 3) linear.
        test: the second render (Mitsuba), same size.
        keypoints_px, keypoints_in_frame: (N, 2) pixels and (N,) bool from the frame record, or None.
        thresholds: overrides of :data:`DEFAULT_THRESHOLDS`.

    Returns:
        JSON-ready dict: ``target_iou``, ``earth_iou``, ``parts`` (name -> ``iou``, ``centroid_px``, pixel
        counts), ``centroid_px``, ``part_confusion`` (fraction of common target pixels with different part ids),
        ``keypoints_inside`` (``{"blender": f, "mitsuba": f}``), ``radiance_ratio_target`` / ``_earth``,
        ``failures`` (list of strings) and ``passed``.
    """
    th = {**DEFAULT_THRESHOLDS, **(thresholds or {})}
    a, b = np.asarray(ref.part_index), np.asarray(test.part_index)
    if a.shape != b.shape:
        raise ValueError(f"part masks differ in size: {a.shape} vs {b.shape}")
    ta, tb = _target(a), _target(b)
    ea, eb = a == EARTH_PART, b == EARTH_PART
    names = list(ref.part_names or test.part_names)
    out: dict[str, Any] = {
        "size": [int(a.shape[1]), int(a.shape[0])],
        "target_pixels": {"blender": int(ta.sum()), "mitsuba": int(tb.sum())},
        "target_iou": _iou(ta, tb),
        "centroid_px": _offset(ta, tb),
        "earth_pixels": {"blender": int(ea.sum()), "mitsuba": int(eb.sum())},
        "earth_iou": _iou(ea, eb),
    }
    both = ta & tb
    out["part_confusion"] = float(np.count_nonzero(a[both] != b[both])) / max(1, int(both.sum()))
    parts: dict[str, Any] = {}
    ids = sorted((set(np.unique(a).tolist()) | set(np.unique(b).tolist())) - {BACKGROUND_PART, EARTH_PART})
    for pid in ids:
        pa, pb = a == pid, b == pid
        name = names[pid - 1] if 0 < pid <= len(names) else f"part{pid}"
        parts[name] = {
            "id": int(pid),
            "pixels": {"blender": int(pa.sum()), "mitsuba": int(pb.sum())},
            "iou": _iou(pa, pb),
            "centroid_px": _offset(pa, pb),
        }
    out["parts"] = parts
    dil = int(th["keypoint_dilate_px"])
    if keypoints_px is not None and keypoints_in_frame is not None:
        out["keypoints_inside"] = {
            "blender": keypoint_fraction(ta, keypoints_px, keypoints_in_frame, dil),
            "mitsuba": keypoint_fraction(tb, keypoints_px, keypoints_in_frame, dil),
        }
        out["keypoints_agree"] = keypoint_agreement(ta, tb, keypoints_px, keypoints_in_frame, dil)
    else:
        out["keypoints_inside"] = {"blender": None, "mitsuba": None}
        out["keypoints_agree"] = None
    out["radiance_target"] = {"blender": _mean_luma(ref.color, both), "mitsuba": _mean_luma(test.color, both)}
    out["radiance_ratio_target"] = _ratio(out["radiance_target"]["mitsuba"], out["radiance_target"]["blender"])
    eb_both = ea & eb
    out["radiance_earth"] = {"blender": _mean_luma(ref.color, eb_both), "mitsuba": _mean_luma(test.color, eb_both)}
    out["radiance_ratio_earth"] = _ratio(out["radiance_earth"]["mitsuba"], out["radiance_earth"]["blender"])

    fails: list[str] = []
    min_px = int(th["min_part_pixels"])
    if th["mask_iou_min"] is not None and out["target_iou"] is not None and out["target_iou"] < th["mask_iou_min"]:
        fails.append(f"target mask IoU {out['target_iou']:.4f} < {th['mask_iou_min']}")
    if th["part_iou_min"] is not None:
        for name, p in parts.items():
            if max(p["pixels"].values()) >= min_px and p["iou"] is not None and p["iou"] < th["part_iou_min"]:
                fails.append(f"part {name!r} mask IoU {p['iou']:.4f} < {th['part_iou_min']}")
    if (
        th["earth_iou_min"] is not None
        and max(out["earth_pixels"].values()) >= min_px
        and out["earth_iou"] is not None
        and out["earth_iou"] < th["earth_iou_min"]
    ):
        fails.append(f"Earth mask IoU {out['earth_iou']:.4f} < {th['earth_iou_min']}")
    if (ta.any() != tb.any()) and th["mask_iou_min"] is not None:
        fails.append("the target is visible in only one render")
    if (
        th["centroid_px_max"] is not None
        and out["centroid_px"] is not None
        and out["centroid_px"] > th["centroid_px_max"]
    ):
        fails.append(f"target centroid offset {out['centroid_px']:.3f} px > {th['centroid_px_max']}")
    # Keypoints: the renders must agree on which in-frame keypoints fall on the target. (A keypoint can be off
    # both silhouettes for a legitimate reason: the tip of a panel seen edge-on covers no pixel centre.)
    agree = out["keypoints_agree"]
    if th["keypoint_fraction_min"] is not None and agree is not None and agree < th["keypoint_fraction_min"]:
        fails.append(f"the renders agree on {agree:.1%} of the in-frame keypoints < {th['keypoint_fraction_min']:.0%}")
    for key in ("radiance_ratio_target", "radiance_ratio_earth"):
        rng = th[key]
        if rng is not None and out[key] is not None and not (rng[0] <= out[key] <= rng[1]):
            fails.append(f"{key} {out[key]:.3f} outside [{rng[0]}, {rng[1]}]")
    out["failures"] = fails
    out["passed"] = not fails
    return out


# ------------------------------------------------------------------------------------------------ images
def _display(color: np.ndarray, exposure: float) -> np.ndarray:
    """Linear colour -> 8-bit sRGB-ish BGR preview (exposure, clip, gamma 1/2.2)."""
    x = np.clip(np.nan_to_num(np.asarray(color, dtype=np.float32)) * float(exposure), 0.0, 1.0) ** (1 / 2.2)
    return np.ascontiguousarray((x[..., ::-1] * 255.0 + 0.5).astype(np.uint8))


def difference_image(ref_part: np.ndarray, test_part: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 BGR: grey = target in both with the same part, yellow = target in both but different parts,
    red = target only in the reference (Blender), green = target only in the test render (Mitsuba), dark blue =
    Earth in both, magenta = Earth in exactly one, black = background in both."""
    a, b = np.asarray(ref_part), np.asarray(test_part)
    ta, tb = _target(a), _target(b)
    ea, eb = a == EARTH_PART, b == EARTH_PART
    img = np.zeros((*a.shape, 3), np.uint8)
    img[ea & eb] = (90, 30, 10)
    img[ea ^ eb] = (200, 0, 200)
    img[ta & tb & (a == b)] = (170, 170, 170)
    img[ta & tb & (a != b)] = (0, 220, 255)
    img[ta & ~tb] = (0, 0, 255)
    img[tb & ~ta] = (0, 220, 0)
    return img


def side_by_side(ref: RenderResult, test: RenderResult, exposure: float) -> np.ndarray:
    """(H, 3 W + 4, 3) uint8 BGR: reference colour | test colour | :func:`difference_image` (white 2 px gutters)."""
    h = ref.color.shape[0]
    gutter = np.full((h, 2, 3), 255, np.uint8)
    return np.concatenate(
        [
            _display(ref.color, exposure),
            gutter,
            _display(test.color, exposure),
            gutter,
            difference_image(ref.part_index, test.part_index),
        ],
        axis=1,
    )


# ------------------------------------------------------------------------------------------------ driver
def _json_safe(o: Any) -> Any:
    if isinstance(o, dict):
        return {str(k): _json_safe(v) for k, v in o.items()}
    if isinstance(o, list | tuple):
        return [_json_safe(v) for v in o]
    if isinstance(o, np.generic):
        o = o.item()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    return o


def crosscheck(
    root: str | Path,
    frames: Iterable[int],
    out_dir: str | Path | None = None,
    thresholds: Mapping[str, Any] | None = None,
    *,
    backend: Any | None = None,
    write_images: bool = True,
) -> dict[str, Any]:
    """Re-render frames of a dataset with Mitsuba and compare them with the dataset's own (Blender) EXRs.

    Args:
        root: dataset folder (with ``cpdgen.json``, ``render/records/<stem>.json`` and ``render/exr/<stem>.exr``;
            the EXRs exist when ``output.keep_exr`` was on).
        frames: 0-based frame indices (e.g. ``range(0, 20)``); indices beyond the dataset are ignored.
        out_dir: where ``crosscheck.json`` and the PNGs go (default ``<root>/crosscheck``).
        thresholds: overrides of :data:`DEFAULT_THRESHOLDS`.
        backend: the second renderer (anything with ``render(spec) -> RenderResult``); default a
            :class:`cpdgen.backends.mitsuba.MitsubaBackend` with the dataset's render settings (size, samples,
            bounces, quality), closed at the end. A given backend is not closed.
        write_images: write the side-by-side PNGs.

    Returns:
        the report (also written as ``crosscheck.json``): ``frames`` (per frame: the :func:`compare_renders`
        metrics, or ``error``), ``summary`` (worst IoUs, largest centroid offset, mean radiance ratios),
        ``thresholds``, ``backend`` info, ``failed_frames`` and ``passed`` (every requested frame present and
        within the thresholds).
    """
    from .backends import create_backend
    from .dataset import DatasetPlan
    from .exr import read_render_exr
    from .labels import DatasetLayout, atomic_write_text, frame_spec, image_filename
    from .pipeline import load_dataset_config
    from .scenes import load_scene

    root = Path(root)
    cfg = load_dataset_config(root)
    layout = DatasetLayout.from_config(root, cfg)
    plan = DatasetPlan.from_config(cfg)
    scene = load_scene(cfg.scene.name)
    out = Path(out_dir) if out_dir is not None else root / "crosscheck"
    out.mkdir(parents=True, exist_ok=True)
    th = {**DEFAULT_THRESHOLDS, **(thresholds or {})}
    unknown = sorted(set(th) - set(DEFAULT_THRESHOLDS))
    if unknown:
        raise ValueError(f"unknown crosscheck thresholds {unknown}; expected keys among {sorted(DEFAULT_THRESHOLDS)}")
    idx = [int(k) for k in frames if 0 <= int(k) < cfg.dataset.frames]
    own = backend is None
    be = create_backend("mitsuba", render=cfg.render, asset=plan.asset, scene=scene) if own else backend
    report: dict[str, Any] = {"root": str(root), "thresholds": th, "frames": {}}
    t_start = time.perf_counter()
    try:
        for k in idx:
            name = image_filename(k, cfg.output.image_format)
            stem = Path(name).stem
            entry: dict[str, Any] = {"filename": name}
            rec_path, exr_path = layout.record_path(name), layout.exr_path(name)
            try:
                rec = json.loads(rec_path.read_text())
            except FileNotFoundError:
                entry.update(error=f"no frame record {rec_path} (frame not rendered)", passed=False)
                report["frames"][str(k)] = entry
                continue
            if not exr_path.is_file():
                entry.update(error=f"no EXR {exr_path} (output.keep_exr was off?)", passed=False)
                report["frames"][str(k)] = entry
                continue
            ref = read_render_exr(exr_path)
            spec = frame_spec(rec, cfg, plan.camera, scene.earth)
            t0 = time.perf_counter()
            test = be.render(spec)
            entry["mitsuba_seconds"] = time.perf_counter() - t0
            entry["blender_seconds"] = ref.render_seconds
            entry["reference_backend"] = ref.backend
            entry.update(
                compare_renders(
                    ref,
                    test,
                    np.asarray(rec.get("keypoints_px", np.zeros((0, 2)))),
                    np.asarray(rec.get("keypoints_in_frame", np.zeros(0, bool))),
                    th,
                )
            )
            if write_images:
                png = out / f"{stem}.png"
                ok, buf = cv2.imencode(".png", side_by_side(ref, test, cfg.postprocess.exposure))
                if ok:
                    png.write_bytes(buf.tobytes())
                    entry["image"] = png.name
            report["frames"][str(k)] = entry
            log.info(
                "crosscheck %s: target IoU %s, centroid %s px, %s",
                name,
                _fmt(entry.get("target_iou")),
                _fmt(entry.get("centroid_px")),
                "ok" if entry["passed"] else "; ".join(entry["failures"]),
            )
        info = getattr(be, "variant", None)
        report["backend"] = {
            "name": getattr(be, "name", type(be).__name__),
            "variant": info,
            "samples": int(cfg.render.samples),
            "size": [plan.camera.width, plan.camera.height],
        }
    finally:
        if own:
            be.close()
    entries = list(report["frames"].values())
    ok_entries = [e for e in entries if "error" not in e]

    def vals(key: str) -> list[float]:
        return [e[key] for e in ok_entries if e.get(key) is not None]

    part_ious = [p["iou"] for e in ok_entries for p in e["parts"].values() if p["iou"] is not None]
    report["summary"] = {
        "frames_requested": len(idx),
        "frames_compared": len(ok_entries),
        "target_iou_min": min(vals("target_iou"), default=None),
        "target_iou_mean": _mean(vals("target_iou")),
        "part_iou_min": min(part_ious, default=None),
        "earth_iou_min": min(vals("earth_iou"), default=None),
        "centroid_px_max": max(vals("centroid_px"), default=None),
        "radiance_ratio_target_mean": _mean(vals("radiance_ratio_target")),
        "radiance_ratio_earth_mean": _mean(vals("radiance_ratio_earth")),
        "seconds": time.perf_counter() - t_start,
    }
    report["failed_frames"] = [int(k) for k, e in report["frames"].items() if not e.get("passed")]
    report["passed"] = bool(idx) and not report["failed_frames"]
    report = _json_safe(report)
    atomic_write_text(out / "crosscheck.json", json.dumps(report, indent=1, allow_nan=False) + "\n")
    return report


def _mean(x: list[float]) -> float | None:
    return float(np.mean(x)) if x else None


def _fmt(x: Any) -> str:
    return "n/a" if x is None else f"{x:.4f}"
