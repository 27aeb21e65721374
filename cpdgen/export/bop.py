"""BOP export (scene-wise format of the BOP benchmark): one scene per split, image id = frame index.

Layout::

    <out>/camera.json                           cx, cy, fx, fy, width, height, depth_scale (+ dist_coeffs if any)
    <out>/models/obj_000001.ply                 the target at hinge angle 0, millimetres (binary PLY, double xyz)
    <out>/models/models_info.json               {"1": {diameter, min_x, min_y, min_z, size_x, size_y, size_z}} (mm)
    <out>/<split>/000000/scene_camera.json      {im_id: {cam_K (row-major 9), depth_scale}}
    <out>/<split>/000000/scene_gt.json          {im_id: [{cam_R_m2c (row-major 9), cam_t_m2c (mm), obj_id: 1}]}
    <out>/<split>/000000/scene_gt_info.json     {im_id: [{bbox_obj, bbox_visib, px_count_all, px_count_valid,
                                                          px_count_visib, visib_fract}]}
    <out>/<split>/000000/gray/000000.png        (rgb/ when postprocess.grayscale is off)
    <out>/<split>/000000/depth/000000.png       uint16, depth_mm = value * depth_scale, 0 off the target
    <out>/<split>/000000/mask/000000_000000.png       full silhouette in the frame (analytic, with distortion)
    <out>/<split>/000000/mask_visib/000000_000000.png visible target pixels (the rendered mask)
    <out>/export_info.json

The image id of a frame is its 0-based frame index (``img000001.jpg`` is im_id 0), so ids are unique across the
split scenes. ``depth_scale`` (mm per unit) is the smallest value of the 1-2-5 series with
``65535 * depth_scale >= (pose.distance.max_m + bounding_radius_m) * 1000``: 2 mm for CPD's 36-70 m ranges (1 mm
would overflow at 65.5 m, 0.1 mm at 6.5 m). Boxes follow bop_toolkit's ``calc_2d_bbox``: ``[x_min, y_min, x_max -
x_min, y_max - y_min]`` of pixel indices, ``[-1, -1, -1, -1]`` when nothing is visible.
"""

from __future__ import annotations

import logging
import math
from pathlib import Path
from typing import Any

import numpy as np

from ..labels import atomic_write_bytes
from .common import ExportSource, box_of_mask, model_mesh, nice_ceil, write_json, write_ply

__all__ = [
    "BOP_SCHEMAS",
    "bop_bbox",
    "choose_depth_scale",
    "export_bop",
    "models_info",
    "validate_bop",
]

log = logging.getLogger(__name__)

#: Largest padded canvas (pixels) rasterised for ``bbox_obj`` / ``px_count_all`` (or 4x the image if larger).
MAX_CANVAS_PIXELS = 1 << 24
UINT16_MAX = 65535

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_NONNEG_INT = {"type": "integer", "minimum": 0}
_BOX = {"type": "array", "items": _INT, "minItems": 4, "maxItems": 4}
_IMID = "^[0-9]+$"

#: JSON Schemas (draft 2020-12) of the BOP files this exporter writes (checked by :func:`validate_bop`).
BOP_SCHEMAS: dict[str, dict[str, Any]] = {
    "camera": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "BOP camera.json",
        "type": "object",
        "required": ["cx", "cy", "fx", "fy", "width", "height", "depth_scale"],
        "properties": {
            "cx": _NUM,
            "cy": _NUM,
            "fx": {"type": "number", "exclusiveMinimum": 0},
            "fy": {"type": "number", "exclusiveMinimum": 0},
            "width": {"type": "integer", "minimum": 1},
            "height": {"type": "integer", "minimum": 1},
            "depth_scale": {"type": "number", "exclusiveMinimum": 0},
            "dist_coeffs": {"type": "array", "items": _NUM},
        },
    },
    "scene_camera": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "BOP scene_camera.json",
        "type": "object",
        "patternProperties": {
            _IMID: {
                "type": "object",
                "required": ["cam_K", "depth_scale"],
                "properties": {
                    "cam_K": {"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9},
                    "depth_scale": {"type": "number", "exclusiveMinimum": 0},
                    "cam_R_w2c": {"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9},
                    "cam_t_w2c": {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3},
                },
                "additionalProperties": False,
            }
        },
        "additionalProperties": False,
    },
    "scene_gt": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "BOP scene_gt.json",
        "type": "object",
        "patternProperties": {
            _IMID: {
                "type": "array",
                "items": {
                    "type": "object",
                    "required": ["cam_R_m2c", "cam_t_m2c", "obj_id"],
                    "properties": {
                        "cam_R_m2c": {"type": "array", "items": _NUM, "minItems": 9, "maxItems": 9},
                        "cam_t_m2c": {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3},
                        "obj_id": {"type": "integer", "minimum": 1},
                    },
                    "additionalProperties": False,
                },
            }
        },
        "additionalProperties": False,
    },
    "scene_gt_info": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "BOP scene_gt_info.json",
        "type": "object",
        "patternProperties": {
            _IMID: {
                "type": "array",
                "items": {
                    "type": "object",
                    "required": [
                        "bbox_obj",
                        "bbox_visib",
                        "px_count_all",
                        "px_count_valid",
                        "px_count_visib",
                        "visib_fract",
                    ],
                    "properties": {
                        "bbox_obj": _BOX,
                        "bbox_visib": _BOX,
                        "px_count_all": _NONNEG_INT,
                        "px_count_valid": _NONNEG_INT,
                        "px_count_visib": _NONNEG_INT,
                        "visib_fract": {"type": "number", "minimum": 0, "maximum": 1},
                    },
                    "additionalProperties": False,
                },
            }
        },
        "additionalProperties": False,
    },
    "models_info": {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "BOP models_info.json",
        "type": "object",
        "patternProperties": {
            _IMID: {
                "type": "object",
                "required": ["diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"],
                "properties": {
                    "diameter": {"type": "number", "exclusiveMinimum": 0},
                    "min_x": _NUM,
                    "min_y": _NUM,
                    "min_z": _NUM,
                    "size_x": {"type": "number", "minimum": 0},
                    "size_y": {"type": "number", "minimum": 0},
                    "size_z": {"type": "number", "minimum": 0},
                    "symmetries_discrete": {"type": "array"},
                    "symmetries_continuous": {"type": "array"},
                },
            }
        },
        "additionalProperties": False,
    },
}


# ------------------------------------------------------------------------------------------------ helpers
def choose_depth_scale(max_depth_m: float) -> float:
    """Depth unit (mm per uint16 step) so that ``max_depth_m`` fits: the 1-2-5 series ceiling of range / 65535."""
    return nice_ceil(float(max_depth_m) * 1000.0 / UINT16_MAX)


def bop_bbox(mask: np.ndarray, offset_xy: tuple[int, int] = (0, 0)) -> list[int]:
    """bop_toolkit ``calc_2d_bbox`` of a bool mask: ``[x_min, y_min, x_max - x_min, y_max - y_min]`` (pixel indices,
    shifted by ``offset_xy``), ``[-1, -1, -1, -1]`` when empty."""
    b = box_of_mask(mask)
    if b is None:
        return [-1, -1, -1, -1]
    c0, r0, c1, r1 = b
    return [c0 + offset_xy[0], r0 + offset_xy[1], c1 - c0, r1 - r0]


def models_info(vertices_mm: np.ndarray) -> dict[str, float]:
    """BOP ``models_info`` entry of a model (mm): diameter (largest vertex distance) and axis-aligned extent."""
    v = np.asarray(vertices_mm, dtype=np.float64)
    from scipy.spatial import ConvexHull
    from scipy.spatial.distance import pdist

    try:
        hv = v[ConvexHull(v).vertices]
    except Exception:  # degenerate (flat) model: all vertices
        hv = v
    lo, hi = v.min(axis=0), v.max(axis=0)
    return {
        "diameter": float(pdist(hv).max()) if len(hv) > 1 else 0.0,
        "min_x": float(lo[0]),
        "min_y": float(lo[1]),
        "min_z": float(lo[2]),
        "size_x": float(hi[0] - lo[0]),
        "size_y": float(hi[1] - lo[1]),
        "size_z": float(hi[2] - lo[2]),
    }


def _posed_vertices_cam(src: ExportSource, rec: dict[str, Any], meshes: dict[str, Any]) -> np.ndarray:
    from ..mesh import part_transforms

    R, t = src.pose(rec)
    T = part_transforms(src.asset, src.panel_angles(rec))
    out = []
    for part in src.asset.parts:
        v = np.asarray(meshes[part.name].vertices, dtype=np.float64)
        Tp = T[part.name]
        out.append((v @ Tp[:3, :3].T + Tp[:3, 3]) @ R.T + t)
    return np.concatenate(out)


def _canvas_silhouette(src: ExportSource, rec: dict[str, Any], meshes: dict[str, Any]) -> tuple[np.ndarray, int, int]:
    """Pinhole silhouette of the whole target on a canvas that holds all of it: (mask, x0, y0) with canvas pixel
    (0, 0) at image pixel (x0, y0). Raises ValueError when the target is (partly) behind the camera or too big."""
    from ..mesh import silhouette_mask

    cam = src.camera
    K = cam.K
    v = _posed_vertices_cam(src, rec, meshes)
    z = v[:, 2]
    if not (z > 1e-6).all():
        raise ValueError("part of the target is behind the camera")
    u = K[0, 0] * v[:, 0] / z + K[0, 2]
    w = K[1, 1] * v[:, 1] / z + K[1, 2]
    x0, x1 = math.floor(u.min()) - 1, math.ceil(u.max()) + 1
    y0, y1 = math.floor(w.min()) - 1, math.ceil(w.max()) + 1
    wc, hc = x1 - x0 + 1, y1 - y0 + 1
    if wc * hc > max(MAX_CANVAS_PIXELS, 4 * cam.width * cam.height):
        raise ValueError(f"canvas {wc}x{hc} too large")
    Kc = K.copy()
    Kc[0, 2] -= x0
    Kc[1, 2] -= y0
    R, t = src.pose(rec)
    return silhouette_mask(src.asset, meshes, src.panel_angles(rec), R, t, Kc, wc, hc, None), x0, y0


def _distorted_all(
    canvas: np.ndarray, x0: int, y0: int, mask_full: np.ndarray, px_all: int, bbox_obj: list[int]
) -> tuple[int, list[int]]:
    """``px_count_all`` and ``bbox_obj`` with lens distortion: the distorted in-frame silhouette plus the pinhole
    estimate of the truncated part (distortion is not defined far outside the frame)."""
    H, W = mask_full.shape
    hc, wc = canvas.shape
    r0, c0, r1, c1 = max(0, -y0), max(0, -x0), min(hc, H - y0), min(wc, W - x0)
    inside = int(canvas[r0:r1, c0:c1].sum()) if r1 > r0 and c1 > c0 else 0
    truncated = px_all - inside
    b_in = bop_bbox(mask_full)
    if truncated == 0 or b_in[0] < 0:
        return int(mask_full.sum()) + truncated, (b_in if truncated == 0 else bbox_obj)
    xa, ya = min(b_in[0], bbox_obj[0]), min(b_in[1], bbox_obj[1])
    xb = max(b_in[0] + b_in[2], bbox_obj[0] + bbox_obj[2])
    yb = max(b_in[1] + b_in[3], bbox_obj[1] + bbox_obj[3])
    return int(mask_full.sum()) + truncated, [xa, ya, xb - xa, yb - ya]


def _png(img: np.ndarray) -> bytes:
    import cv2

    ok, buf = cv2.imencode(".png", np.ascontiguousarray(img))
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()


def _mask_png(mask: np.ndarray) -> bytes:
    return _png(np.asarray(mask, dtype=bool).astype(np.uint8) * np.uint8(255))


# ------------------------------------------------------------------------------------------------ export
def export_bop(src: ExportSource, out: Path, *, depth_scale: float | None = None) -> Path:
    """Write the BOP export of a dataset into ``out`` (see the module docstring). Returns ``out``.

    Args:
        src: the dataset.
        out: output folder (the BOP dataset folder).
        depth_scale: depth unit in mm (default: :func:`choose_depth_scale` of the largest possible range).
    """
    import cv2

    out = Path(out)
    cam = src.camera
    W, H = cam.width, cam.height
    K = cam.K
    max_range_m = max(
        [float(src.cfg.pose.distance.max_m)] + [float(r.get("distance_m", 0.0)) for r in src.records]
    ) + float(src.asset.bounding_radius_m)
    ds = float(depth_scale) if depth_scale is not None else choose_depth_scale(max_range_m)
    if ds * UINT16_MAX < max_range_m * 1000.0:
        log.warning("depth_scale %g mm overflows beyond %.1f m (ranges reach %.1f m)", ds, ds * 65.535, max_range_m)
    if cam.has_distortion:
        log.warning(
            "the camera has lens distortion, which BOP cannot describe: images, masks and depth are the distorted "
            "ones; camera.json carries dist_coeffs; the truncated part in bbox_obj / px_count_all is the pinhole one"
        )
    camera_json: dict[str, Any] = {
        "cx": float(K[0, 2]),
        "cy": float(K[1, 2]),
        "depth_scale": ds,
        "fx": float(K[0, 0]),
        "fy": float(K[1, 1]),
        "height": int(H),
        "width": int(W),
    }
    if cam.has_distortion:
        camera_json["dist_coeffs"] = [float(c) for c in cam.dist_coeffs]
    write_json(out / "camera.json", camera_json, indent=2)

    meshes = src.meshes()
    info_model = None
    if meshes is not None:
        v, f, n = model_mesh(src.asset)
        v_mm = v * 1000.0
        write_ply(out / "models" / "obj_000001.ply", v_mm, f, n)
        info_model = models_info(v_mm)
        write_json(out / "models" / "models_info.json", {"1": info_model}, indent=2)
    else:
        log.warning("no mesh (trimesh missing): models/ not written, bbox_obj from the keypoints")

    img_dir = "gray" if src.grayscale else "rgb"
    counts = {"images": 0, "depth": 0, "masks_rendered": 0}
    cam_K = [float(x) for x in K.reshape(-1)]
    for split, recs in src.by_split().items():
        scene = out / split / "000000"
        scene.mkdir(parents=True, exist_ok=True)
        sc_cam: dict[str, Any] = {}
        sc_gt: dict[str, Any] = {}
        sc_info: dict[str, Any] = {}
        for rec in recs:
            im_id = int(rec["frame_index"])
            key = str(im_id)
            R, t = src.pose(rec)
            sc_cam[key] = {"cam_K": cam_K, "depth_scale": ds}
            sc_gt[key] = [
                {
                    "cam_R_m2c": [float(x) for x in R.reshape(-1)],
                    "cam_t_m2c": [float(x) * 1000.0 for x in t],
                    "obj_id": 1,
                }
            ]
            # --- image
            ip = src.image_path(rec)
            if ip.is_file():
                img = cv2.imread(str(ip), cv2.IMREAD_UNCHANGED)
                if img is None:
                    raise ValueError(f"{ip}: cannot decode the image")
                if src.grayscale and img.ndim == 3:
                    img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
                elif not src.grayscale and img.ndim == 2:
                    img = cv2.cvtColor(img, cv2.COLOR_GRAY2BGR)
                atomic_write_bytes(scene / img_dir / f"{im_id:06d}.png", _png(img))
                counts["images"] += 1
            # --- full silhouette in the frame, visible mask, depth
            angles = src.panel_angles(rec)
            mask_full = None
            if meshes is not None:
                from ..mesh import silhouette_mask

                mask_full = silhouette_mask(
                    src.asset, meshes, angles, R, t, K, W, H, cam.dist if cam.has_distortion else None
                )
            exr = None
            if src.exr_path(rec).is_file():
                from ..exr import read_render_exr

                exr = read_render_exr(src.exr_path(rec))
            mask_visib = src.mask(rec)
            if mask_visib is None and exr is not None:
                mask_visib = exr.target_mask()
            if mask_visib is not None:
                counts["masks_rendered"] += 1
            elif src.rendered or mask_full is None:
                mask_visib = np.zeros((H, W), dtype=bool)
            else:  # labels-only: the analytic silhouette is what a render of this single target would show
                mask_visib = mask_full
            if mask_full is None:
                mask_full = mask_visib
            depth_u16 = None
            if exr is not None:
                z = np.asarray(exr.depth, dtype=np.float64)
                on = exr.target_mask() & np.isfinite(z) & (z > 0)
                vals = np.zeros((H, W), dtype=np.float64)
                vals[on] = np.rint(z[on] * 1000.0 / ds)
                if vals.max(initial=0.0) > UINT16_MAX:
                    log.warning("%s: depth beyond %g mm clipped", rec["filename"], UINT16_MAX * ds)
                depth_u16 = np.clip(vals, 0, UINT16_MAX).astype(np.uint16)
                atomic_write_bytes(scene / "depth" / f"{im_id:06d}.png", _png(depth_u16))
                counts["depth"] += 1
            if src.rendered or meshes is not None:
                atomic_write_bytes(scene / "mask" / f"{im_id:06d}_000000.png", _mask_png(mask_full))
                atomic_write_bytes(scene / "mask_visib" / f"{im_id:06d}_000000.png", _mask_png(mask_visib))
            # --- gt info
            px_visib = int(mask_visib.sum())
            bbox_obj: list[int]
            if meshes is not None:
                try:
                    canvas, x0, y0 = _canvas_silhouette(src, rec, meshes)
                    px_all = int(canvas.sum())
                    bbox_obj = bop_bbox(canvas, (x0, y0))
                    if cam.has_distortion:
                        px_all, bbox_obj = _distorted_all(canvas, x0, y0, mask_full, px_all, bbox_obj)
                except ValueError as exc:
                    log.warning("%s: %s; bbox_obj and px_count_all from the frame only", rec["filename"], exc)
                    px_all = int(mask_full.sum())
                    bbox_obj = bop_bbox(mask_full)
            else:
                x_0, y_0, x_1, y_1 = rec["bbox_keypoints_xyxy"]
                bbox_obj = [int(round(x_0)), int(round(y_0)), int(round(x_1 - x_0)), int(round(y_1 - y_0))]
                px_all = px_visib
            px_valid = int(np.count_nonzero(depth_u16[mask_full])) if depth_u16 is not None else 0
            sc_info[key] = [
                {
                    "bbox_obj": bbox_obj if px_visib > 0 else [-1, -1, -1, -1],
                    "bbox_visib": bop_bbox(mask_visib),
                    "px_count_all": px_all,
                    "px_count_valid": px_valid,
                    "px_count_visib": px_visib,
                    "visib_fract": float(min(px_visib / px_all, 1.0)) if px_all > 0 else 0.0,
                }
            ]
        write_json(scene / "scene_camera.json", sc_cam)
        write_json(scene / "scene_gt.json", sc_gt)
        write_json(scene / "scene_gt_info.json", sc_info)
    if counts["images"] == 0:
        log.warning("no images found (labels-only dataset?): wrote annotations, models and analytic masks only")
    write_json(
        out / "export_info.json",
        src.export_info(
            "bop",
            depth_scale=ds,
            depth_unit="depth_mm = png_value * depth_scale; 0 = no target (background and Earth)",
            max_range_m=max_range_m,
            image_dir=img_dir,
            scenes={s: f"{s}/000000" for s in src.split_names},
            im_id="frame_index (img%06d.jpg with number im_id + 1)",
            model="obj_000001.ply: all parts at hinge angle 0, millimetres; articulated panels make the true shape "
            "pose-dependent (see the metadata's panel_angles_rad)",
            models_info=info_model,
            **counts,
        ),
    )
    log.info("BOP export of %d frames -> %s (depth_scale %g mm)", len(src.records), out, ds)
    return out


def validate_bop(out: str | Path) -> list[str]:
    """Check the JSON files of a BOP export against :data:`BOP_SCHEMAS` (needs ``jsonschema``).

    Returns:
        Error messages (``file: path: message``); empty when every file is valid.
    """
    import json

    import jsonschema

    out = Path(out)
    files = [(out / "camera.json", "camera"), (out / "models" / "models_info.json", "models_info")]
    for scene in sorted(p.parent for p in out.glob("*/*/scene_gt.json")):
        files += [
            (scene / "scene_camera.json", "scene_camera"),
            (scene / "scene_gt.json", "scene_gt"),
            (scene / "scene_gt_info.json", "scene_gt_info"),
        ]
    errors = []
    for path, name in files:
        if not path.is_file():
            errors.append(f"{path}: missing")
            continue
        validator = jsonschema.Draft202012Validator(BOP_SCHEMAS[name])
        for e in validator.iter_errors(json.loads(path.read_text())):
            errors.append(f"{path}: {'/'.join(str(p) for p in e.absolute_path) or '(root)'}: {e.message}")
    return errors
