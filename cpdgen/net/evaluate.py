"""Evaluation of the whole pipeline (DN -> ROI -> RN -> EPnP/RANSAC + LM) on a split, per backend.

Backends: ``keras`` (float TensorFlow), ``tflite_float`` and ``tflite_int8`` (the exported files run by the LiteRT
interpreter, so the int8 score is the deployable file's). Every backend goes through the same host code: letterbox,
DN decode, square ROI x 1.15 (expanded to the RN input when smaller), RN crop, keypoints mapped back to the image,
PnP with the camera of ``camera.json`` (K and distortion).

3D keypoints: the per-frame posed keypoints (hinged solar-array keypoints rotated by the frame's
``panel_angles_rad``: in a mission the sun-tracking angle is known from the sun direction). The score with only the
rigid keypoints (those of non-hinged parts) is reported too (``pose_rigid``). ``pose_gt_roi`` crops around the
ground-truth box to isolate the RN from the DN. Metrics come from :mod:`cpdgen.metrics` (SPEC2019 = the paper's E,
SPEC2021; e_q degrees and e_t metres as mean +- std).
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from cpdgen.metrics import pose_errors

from .data import (
    DatasetInfo,
    SplitData,
    apply_affine,
    box_inside,
    box_iou,
    dn_batch,
    invert_affine,
    load_dataset_info,
    load_split,
    rn_batch,
    roi_box,
    roi_from_box,
)
from .detector import decode
from .pose import solve_pose

log = logging.getLogger(__name__)

__all__ = ["evaluate_pipeline", "evaluate_rn_on_gt", "keras_fn", "run_evaluate", "tables_markdown"]

Fn = Callable[[np.ndarray], np.ndarray]


def keras_fn(model: Any) -> Fn:
    """A numpy -> numpy inference function of a Keras model (compiled tf.function, inference mode)."""
    from ._tf import tf

    t = tf()
    f = t.function(lambda x: model(x, training=False), reduce_retracing=True)
    return lambda x: f(t.constant(np.asarray(x, np.float32))).numpy()


def _pnp_all(uv: np.ndarray, data: SplitData, info: DatasetInfo, use: np.ndarray | None, px: float) -> Any:
    qs, ts = [], []
    for i in range(len(data)):
        r = solve_pose(uv[i], data.kp3d[i], info.camera.K, info.camera.dist, reproj_px=px, use=use)
        qs.append(r.q)
        ts.append(r.t)
    return pose_errors(np.array(qs), np.array(ts), data.q, data.t)


def evaluate_pipeline(
    data: SplitData,
    info: DatasetInfo,
    dn: Fn,
    rn: Fn,
    dn_size: int,
    rn_size: int,
    enlarge: float = 1.15,
    expand_small: bool = True,
    reproj_px: float = 5.0,
) -> dict[str, Any]:
    """Run the pipeline image by image (timing each stage) and score it.

    Returns:
        ``dn`` (iou_mean, iou_median, roi_accuracy), ``pose`` / ``pose_rigid`` (PoseErrors.summary()),
        ``keypoint_px`` (mean / median pixel error of the predicted keypoints), ``latency_ms`` (mean per stage:
        dn, rn, pnp, total; dn_infer / rn_infer the network calls alone), ``fps``.
    """
    n = len(data)
    boxes = np.zeros((n, 4))
    uv = np.zeros_like(data.keypoints)
    lat = {k: [] for k in ("dn", "dn_infer", "rn", "rn_infer", "pnp", "total")}
    qs, ts = [], []
    if n:  # warm-up (tracing, allocation) outside the timings
        dn(dn_batch(data, np.array([0]), dn_size)[0])
        rn(rn_batch(data, np.array([0]), rn_size)[0])
    for i in range(n):
        t0 = time.perf_counter()
        x, _, M = dn_batch(data, np.array([i]), dn_size)
        ti = time.perf_counter()
        out = dn(x)
        lat["dn_infer"].append(time.perf_counter() - ti)
        b = decode(out, dn_size)[0, :4]
        Minv = invert_affine(M[0])
        c = apply_affine(Minv, np.array([[b[0], b[1]], [b[2], b[3]]]))
        boxes[i] = [c[0, 0], c[0, 1], c[1, 0], c[1, 1]]
        t1 = time.perf_counter()
        xr, _, Mr = rn_batch(
            data, np.array([i]), rn_size, enlarge=enlarge, expand_small=expand_small, boxes=boxes[i : i + 1]
        )
        ti = time.perf_counter()
        y = rn(xr)
        lat["rn_infer"].append(time.perf_counter() - ti)
        uv[i] = apply_affine(invert_affine(Mr[0]), y[0].reshape(-1, 2) * rn_size - 0.5)
        t2 = time.perf_counter()
        r = solve_pose(uv[i], data.kp3d[i], info.camera.K, info.camera.dist, reproj_px=reproj_px)
        t3 = time.perf_counter()
        qs.append(r.q)
        ts.append(r.t)
        lat["dn"].append(t1 - t0)
        lat["rn"].append(t2 - t1)
        lat["pnp"].append(t3 - t2)
        lat["total"].append(t3 - t0)
    rois = np.array([roi_box(*roi_from_box(b, enlarge)) for b in boxes])
    iou = box_iou(boxes, data.boxes)
    err = pose_errors(np.array(qs), np.array(ts), data.q, data.t)
    kp_err = np.linalg.norm(uv - data.keypoints, axis=-1)
    lat_ms = {k: float(np.mean(v) * 1e3) if v else float("nan") for k, v in lat.items()}
    return {
        "n": n,
        "dn": {
            "iou_mean": float(np.mean(iou)),
            "iou_median": float(np.median(iou)),
            "roi_accuracy": float(np.mean(box_inside(data.boxes, rois))),
        },
        "pose": err.summary(),
        "pose_rigid": _pnp_all(uv, data, info, info.rigid_keypoints, reproj_px).summary(),
        "keypoint_px": {"mean": float(np.mean(kp_err)), "median": float(np.median(kp_err))},
        "latency_ms": lat_ms,
        "fps": 1e3 / lat_ms["total"] if lat_ms["total"] > 0 else float("nan"),
        "pred_boxes": boxes.tolist(),
    }


def evaluate_rn_on_gt(
    data: SplitData, info: DatasetInfo, rn: Fn, rn_size: int, enlarge: float = 1.15, reproj_px: float = 5.0
) -> dict[str, Any]:
    """RN + PnP on ground-truth ROIs (no DN): pose summary, rigid-only summary, keypoint pixel error, MAE."""
    x, y, M = rn_batch(data, np.arange(len(data)), rn_size, enlarge=enlarge)
    p = np.concatenate([rn(x[i : i + 16]) for i in range(0, len(x), 16)]) if len(x) else np.zeros_like(y)
    uv = np.stack([apply_affine(invert_affine(M[i]), p[i].reshape(-1, 2) * rn_size - 0.5) for i in range(len(x))])
    kp_err = np.linalg.norm(uv - data.keypoints, axis=-1)
    return {
        "n": len(data),
        "mae": float(np.mean(np.abs(p - y))),
        "pose": _pnp_all(uv, data, info, None, reproj_px).summary(),
        "pose_rigid": _pnp_all(uv, data, info, info.rigid_keypoints, reproj_px).summary(),
        "keypoint_px": {"mean": float(np.mean(kp_err)), "median": float(np.median(kp_err))},
    }


def _fmt(s: dict[str, Any]) -> str:
    return (
        f"{s['spec2019']:.4f} | {s['spec2021']:.4f} | {s['e_q_deg_mean']:.2f} +- {s['e_q_deg_std']:.2f} | "
        f"{s['e_t_m_mean']:.3f} +- {s['e_t_m_std']:.3f}"
    )


def tables_markdown(res: dict[str, Any]) -> str:
    """The paper's Table 4 / 5 / 7 shapes for an evaluation result (run_evaluate's dict)."""
    b = res["backends"]
    L = [f"# Evaluation on `{res['split']}` ({res['n']} images)", ""]
    L += ["## DN (Table 4 shape)", "", "| DN | IoU mean | IoU median | ROI accuracy |", "|---|---|---|---|"]
    for k, r in b.items():
        d = r["pipeline"]["dn"]
        L.append(f"| {k} | {d['iou_mean']:.4f} | {d['iou_median']:.4f} | {100 * d['roi_accuracy']:.2f} % |")
    L += [
        "",
        "## Pipeline (Table 5 / 7 shape)",
        "",
        "E = SPEC2019 score (the paper's); 3D keypoints posed with the frame's panel angles.",
        "",
        "| backend | E | SPEC2021 | e_q [deg] | e_t [m] | kp err [px] | DN ms | RN ms | PnP ms | total ms | fps |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for k, r in b.items():
        p, lat = r["pipeline"], r["pipeline"]["latency_ms"]
        L.append(
            f"| {k} | {_fmt(p['pose'])} | {p['keypoint_px']['mean']:.2f} | {lat['dn']:.1f} | {lat['rn']:.1f} | "
            f"{lat['pnp']:.1f} | {lat['total']:.1f} | {p['fps']:.1f} |"
        )
    L += [
        "",
        "Medians (means are dominated by a few outliers):",
        "",
        "| backend | E median | e_q median [deg] | e_t median [m] | e_q < 10 deg | kp err median [px] |",
        "|---|---|---|---|---|---|",
    ]
    for k, r in b.items():
        q = r["pipeline"]["pose"]
        L.append(
            f"| {k} | {q.get('spec2019_median', float('nan')):.4f} | {q.get('e_q_deg_median', float('nan')):.2f} | "
            f"{q.get('e_t_m_median', float('nan')):.3f} | {100 * q.get('e_q_below_10deg', float('nan')):.1f} % | "
            f"{r['pipeline']['keypoint_px']['median']:.2f} |"
        )
    L += ["", "## Variants of the pose stage", "", "| backend | case | E | SPEC2021 | e_q [deg] | e_t [m] |"]
    L += ["|---|---|---|---|---|---|"]
    for k, r in b.items():
        L.append(f"| {k} | rigid keypoints only | {_fmt(r['pipeline']['pose_rigid'])} |")
        L.append(f"| {k} | ground-truth ROI | {_fmt(r['gt_roi']['pose'])} |")
    if res.get("models"):
        L += ["", "## Models", "", "| model | file | bytes | params |", "|---|---|---|---|"]
        for k, m in res["models"].items():
            L.append(f"| {k} | {m.get('file', '')} | {m.get('bytes', '')} | {m.get('params', '')} |")
    return "\n".join(L) + "\n"


def load_run_models(run_dir: str | Path) -> tuple[dict[str, Any], Any, Any]:
    """(run.json dict, DN Keras model, RN Keras model) of a run folder written by run_validate."""
    from .detector import build_detector
    from .regressor import build_regressor

    run_dir = Path(run_dir)
    meta = json.loads((run_dir / "run.json").read_text())
    dn = build_detector(meta["dn_input_size"])
    dn.load_weights(str(run_dir / "dn.weights.h5"))
    rn, _ = build_regressor(meta["variant"], meta["n_keypoints"], meta["rn_input_size"], weights=None)
    rn.load_weights(str(run_dir / "rn.weights.h5"))
    return meta, dn, rn


def run_evaluate(
    root: str | Path,
    checkpoint_dir: str | Path,
    split: str = "test",
    *,
    backends: tuple[str, ...] = ("keras", "tflite_float", "tflite_int8"),
    threads: int = 1,
    limit: int | None = None,
    reproj_px: float = 5.0,
    write: bool = True,
) -> dict[str, Any]:
    """Evaluate a trained run (``checkpoint_dir`` written by run_validate) on ``split`` of dataset ``root``.

    When ``split`` is absent from the dataset, falls back to 'validation' (then 'train') with a log line; the
    split used is in the result. Writes ``eval_<split>.json`` and ``eval_<split>.md`` into ``checkpoint_dir``.

    Returns:
        ``{"split", "n", "backends": {name: {"pipeline": ..., "gt_roi": ...}}, "models": ...}``.
    """
    from .export import TFLiteModel

    run_dir = Path(checkpoint_dir)
    info = load_dataset_info(root)
    if split not in info.splits:
        alt = next(s for s in ("validation", "test", "train") if s in info.splits)
        log.warning("split %r not in %s: using %r", split, root, alt)
        split = alt
    data = load_split(info, split, limit)
    meta, dn_k, rn_k = load_run_models(run_dir)
    dsz, rsz, enl = meta["dn_input_size"], meta["rn_input_size"], meta.get("enlarge", 1.15)
    res: dict[str, Any] = {"split": split, "n": len(data), "backends": {}, "models": {}}
    for be in backends:
        if be == "keras":
            dn, rn = keras_fn(dn_k), keras_fn(rn_k)
        else:
            kind = be.split("_", 1)[1]
            files = (run_dir / f"dn_{kind}.tflite", run_dir / f"rn_{kind}.tflite")
            if not all(f.is_file() for f in files):
                log.warning("%s: missing %s, skipped", be, [str(f) for f in files if not f.is_file()])
                continue
            dn, rn = TFLiteModel(files[0], threads), TFLiteModel(files[1], threads)
            for f in files:
                res["models"][f.stem] = {"file": f.name, "bytes": f.stat().st_size}
        log.info("evaluating %s on %d %s images", be, len(data), split)
        res["backends"][be] = {
            "pipeline": evaluate_pipeline(data, info, dn, rn, dsz, rsz, enl, reproj_px=reproj_px),
            "gt_roi": evaluate_rn_on_gt(data, info, rn, rsz, enl, reproj_px),
        }
    from .efficientnet_lite import count_params

    res["models"]["dn_keras"] = {"params": count_params(dn_k)["total"]}
    res["models"]["rn_keras"] = {"params": count_params(rn_k)["total"]}
    if write:
        slim = json.loads(json.dumps(res))
        (run_dir / f"eval_{split}.json").write_text(json.dumps(slim, indent=1))
        (run_dir / f"eval_{split}.md").write_text(tables_markdown(res))
    return res
