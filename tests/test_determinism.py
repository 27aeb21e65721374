"""Frame k is the same whatever the shard layout, the number of frames, or the order frames are made in."""

from __future__ import annotations

import numpy as np

from cpdgen.cli import main
from cpdgen.config import load_config
from cpdgen.dataset import DatasetPlan
from cpdgen.labels import dumps_jsonl


def _plan(root, *overrides):
    return DatasetPlan.from_config(load_config(root / "configs/cpd.yaml", list(overrides)))


def test_one_run_vs_four_disjoint_ranges_byte_identical(root):
    plan = _plan(root, "dataset.frames=2000", "dataset.splits={train: 1600, test: 400}")
    whole = dumps_jsonl(plan.records(range(2000)))
    parts = "".join(dumps_jsonl(plan.records(range(a, a + 500))) for a in (1500, 0, 1000, 500))
    lines_parts = sorted(parts.splitlines(), key=lambda s: int(s.split('"frame_index":')[1].split(",")[0]))
    assert whole == "\n".join(lines_parts) + "\n"


def test_frame_independent_of_dataset_size_and_order(root):
    small = _plan(root, "dataset.frames=100", "dataset.splits={train: 1.0}")
    big = _plan(root, "dataset.frames=5000", "dataset.splits={train: 1.0}")
    a = small.sampler.sample(np.arange(100))
    rev = big.sampler.sample(np.arange(99, -1, -1))
    np.testing.assert_array_equal(a.q_vbs2tango, rev.q_vbs2tango[::-1])
    np.testing.assert_array_equal(a.t_cam_body_m, rev.t_cam_body_m[::-1])
    np.testing.assert_array_equal(a.sun_cam, rev.sun_cam[::-1])
    np.testing.assert_array_equal(a.panel_angles_rad, rev.panel_angles_rad[::-1])
    np.testing.assert_array_equal(a.keypoints_px, rev.keypoints_px[::-1])


def test_chunk_size_does_not_matter(root, monkeypatch):
    plan = _plan(root, "dataset.frames=3000", "dataset.splits={train: 1.0}")
    ref = dumps_jsonl(plan.records(range(3000)))
    monkeypatch.setattr(type(plan.sampler), "chunk", 257)
    assert dumps_jsonl(plan.records(range(3000))) == ref


def test_cli_sample_is_reproducible_and_partial_runs_agree(root, tmp_path):
    cfg = str(root / "configs/demo.yaml")
    assert main(["sample", cfg, "--out", str(tmp_path / "a")]) == 0
    assert main(["sample", cfg, "--out", str(tmp_path / "b")]) == 0
    for rel in (
        "synthetic/train.json",
        "synthetic/validation.json",
        "synthetic/metadata.jsonl",
        "camera.json",
        "models/tangoPoints.mat",
    ):
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes(), rel
    # four partial runs: their metadata lines concatenated equal the whole run's
    lines = []
    for a, b in ((0, 6), (6, 12), (12, 18), (18, 24)):
        assert main(["sample", cfg, "--out", str(tmp_path / f"p{a}"), "--frames", f"{a}:{b}"]) == 0
        lines += (tmp_path / f"p{a}" / "synthetic/metadata.jsonl").read_text().splitlines()
    assert "\n".join(lines) + "\n" == (tmp_path / "a" / "synthetic/metadata.jsonl").read_text()


def test_seed_is_recorded_and_changes_everything(root):
    p1 = _plan(root, "dataset.frames=10", "dataset.splits={train: 1.0}")
    p2 = _plan(root, "dataset.frames=10", "dataset.splits={train: 1.0}", "dataset.seed=99")
    r1, r2 = p1.records(range(10)), p2.records(range(10))
    assert all(r["dataset_seed"] == 2023 for r in r1) and all(r["dataset_seed"] == 99 for r in r2)
    assert len({r["frame_seed"] for r in r1}) == 10
    assert all(a["q_vbs2tango"] != b["q_vbs2tango"] for a, b in zip(r1, r2))
