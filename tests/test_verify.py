"""`cpdgen verify` passes on datasets cpdgen makes and fails on deliberately broken ones."""

from __future__ import annotations

import json

import numpy as np
import pytest
from analytic_backend import AnalyticBackend

from cpdgen.cli import main
from cpdgen.config import load_config
from cpdgen.conventions import rotation_from_speed_quat, speed_quat_from_rotation
from cpdgen.pipeline import ShardRenderer, merge
from cpdgen.verify import verify_dataset

OVR = ["dataset.frames=16", "camera.width=320", "camera.height=200", "camera.pixel_pitch_um=35.16"]


@pytest.fixture(scope="module")
def rendered(tmp_path_factory, root):
    out = tmp_path_factory.mktemp("verify") / "ds"
    cfg = load_config(root / "configs/demo.yaml", OVR)
    ShardRenderer(cfg, out, range(16), progress=False, backend_factory=lambda n, c, a, s: AnalyticBackend(a)).run()
    merge(out)
    return out


def _copy(src, dst):
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_verify_passes_on_rendered_and_labels_only(rendered, root, tmp_path, capsys):
    rep = verify_dataset(rendered)
    assert rep.ok, rep.table()
    assert rep.checks["silhouette"].checked == 16 and rep.checks["silhouette"].value > 0.98
    assert rep.checks["origin_in_mask"].checked > 0
    assert main(["verify", str(rendered)]) == 0
    out = capsys.readouterr().out
    assert "silhouette" in out and "verify             ok" in out
    assert json.loads((rendered / "verify.json").read_text())["ok"] is True
    assert (
        main(
            [
                "sample",
                str(root / "configs/speed.yaml"),
                "--out",
                str(tmp_path / "sp"),
                "--set",
                "dataset.frames=200",
                "--set",
                "dataset.splits={train: 150, test: 50}",
            ]
        )
        == 0
    )
    rep = verify_dataset(tmp_path / "sp")
    assert rep.ok, rep.table()
    assert rep.checks["silhouette"].skipped


def _rewrite(ds, fn):
    """Apply fn(q, r) -> (q, r) consistently to split files and metadata, recomputing keypoints from the new labels."""
    from cpdgen.assets import load_asset
    from cpdgen.camera import CameraModel

    cam = CameraModel.from_camera_json(json.loads((ds / "camera.json").read_text()))
    asset = load_asset("cosmo")
    lines = []
    for line in (ds / "synthetic/metadata.jsonl").read_text().splitlines():
        rec = json.loads(line)
        q, r = fn(np.array(rec["q_vbs2tango"]), np.array(rec["r_Vo2To_vbs_true"]))
        rec["q_vbs2tango"], rec["r_Vo2To_vbs_true"] = q.tolist(), r.tolist()
        ang = np.array([rec["panel_angles_rad"][p.name] for p in asset.hinged_parts])
        uv = cam.project(asset.keypoints_posed(ang), rotation_from_speed_quat(q), r)
        rec["keypoints_px"] = uv.tolist()
        rec["bbox_keypoints_xyxy"] = [*uv.min(0).tolist(), *uv.max(0).tolist()]
        lines.append(json.dumps(rec))
    (ds / "synthetic/metadata.jsonl").write_text("\n".join(lines) + "\n")
    for split in ("train", "validation"):
        p = ds / f"synthetic/{split}.json"
        entries = json.loads(p.read_text())
        for e in entries:
            q, r = fn(np.array(e["q_vbs2tango_true"]), np.array(e["r_Vo2To_vbs_true"]))
            e["q_vbs2tango_true"], e["r_Vo2To_vbs_true"] = q.tolist(), r.tolist()
        p.write_text(json.dumps(entries))


def test_transposed_rotation_is_caught(rendered, tmp_path):
    ds = _copy(rendered, tmp_path / "t")
    _rewrite(ds, lambda q, r: (speed_quat_from_rotation(rotation_from_speed_quat(q).T), r))
    rep = verify_dataset(ds)
    assert not rep.ok and not rep.checks["silhouette"].ok  # labels self-consistent: only the pixels tell
    assert rep.checks["keypoints"].ok and rep.checks["pnp"].ok


def test_flipped_camera_axis_is_caught(rendered, tmp_path):
    ds = _copy(rendered, tmp_path / "f")
    F = np.diag([1.0, -1.0, -1.0])  # camera turned about x: y and z flipped (Blender vs OpenCV axes)

    def flip(q, r):
        return speed_quat_from_rotation(F @ rotation_from_speed_quat(q)), np.array([r[0], -r[1], r[2]])

    _rewrite(ds, flip)
    rep = verify_dataset(ds)
    assert not rep.checks["silhouette"].ok


def test_principal_point_shift_is_caught(rendered, tmp_path):
    ds = _copy(rendered, tmp_path / "p")
    cj = json.loads((ds / "camera.json").read_text())
    cj["ccx"] += 1.0
    cj["cameraMatrix"][0][2] += 1.0
    (ds / "camera.json").write_text(json.dumps(cj))
    rep = verify_dataset(ds)
    assert not rep.checks["keypoints"].ok
    assert "differ from the labels by 1 px" in rep.checks["keypoints"].failed[0]


def test_split_file_tampering_and_format_errors_are_caught(rendered, tmp_path):
    ds = _copy(rendered, tmp_path / "s")
    p = ds / "synthetic/train.json"
    entries = json.loads(p.read_text())
    entries[0]["q_vbs2tango_true"] = [1.0, 0.1, 0.0, 0.0]  # not unit
    entries[1]["extra"] = 1
    entries[2]["r_Vo2To_vbs_true"][0] += 0.01
    p.write_text(json.dumps(entries))
    rep = verify_dataset(ds)
    assert len(rep.checks["format"].failed) == 2
    assert not rep.checks["labels_agree"].ok
    assert main(["verify", str(ds)]) == 1


def test_distribution_check_catches_wrong_distances(rendered, tmp_path, root):
    cfg = load_config(
        root / "configs/demo.yaml", ["dataset.frames=300", "pose.distance.mean_m=60", "pose.distance.sigma_m=3"]
    )
    from cpdgen.dataset import sample_dataset

    sample_dataset(cfg, tmp_path / "d")
    prov = json.loads((tmp_path / "d/cpdgen.json").read_text())
    prov["config"]["pose"]["distance"]["mean_m"] = 36.0  # claim CPD's distribution
    prov["config"]["pose"]["distance"]["sigma_m"] = 10.0
    (tmp_path / "d/cpdgen.json").write_text(json.dumps(prov))
    rep = verify_dataset(tmp_path / "d")
    assert not rep.checks["distance_ks"].ok and rep.checks["attitude_uniform"].ok
