"""Rotational symmetry check of targets (cpdgen.symmetry): boxes are symmetric, the shipped COSMO-like target is
not (its X-band antenna breaks the half turn about x), and the same target without that antenna is."""

from __future__ import annotations

import numpy as np
import pytest

from cpdgen.assets import load_asset
from cpdgen.symmetry import asset_symmetries, pixels_to_metres, sample_surface, symmetries_of_points


def _box_points(half: tuple[float, float, float], n: int = 20000, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-1, 1, (n, 3)) * half
    k = rng.integers(0, 3, n)
    p[np.arange(n), k] = np.sign(rng.uniform(-1, 1, n)) * np.asarray(half)[k]  # onto a face
    return p


def test_box_has_the_three_half_turns_and_no_quarter_turn():
    found, every = symmetries_of_points(_box_points((0.9, 0.5, 1.5)), tol_m=0.2)
    names = {s.name for s in found}
    assert {"180 deg about body x", "180 deg about body y", "180 deg about body z"} <= names
    assert not any(s.angle_deg in (90.0, 270.0) for s in found)
    assert len(every) >= 9 and all(e["hausdorff_m"] >= 0 for e in every)


def test_cube_has_quarter_turns_and_an_offset_stub_breaks_them():
    cube = _box_points((1.0, 1.0, 1.0))
    assert any(s.name == "90 deg about body z" for s in symmetries_of_points(cube, 0.2)[0])
    stub = np.column_stack([np.full(400, 1.6), np.random.default_rng(1).uniform(0.3, 0.5, (400, 2))])
    found, _ = symmetries_of_points(np.concatenate([cube, stub]), 0.2)
    assert found == []


def test_shipped_cosmo_is_not_symmetric():
    found, every = asset_symmetries(load_asset("cosmo"), tol_m=0.3)
    assert found == []
    half_x = next(e for e in every if e["name"] == "180 deg about body x")
    assert half_x["hausdorff_m"] > 0.8  # the X-band disc lands ~1 m away from any surface


def test_cosmo_without_its_antenna_is_symmetric_and_swaps_the_keypoints():
    asset = load_asset("cosmo")
    p = sample_surface(asset)
    p = p[p[:, 0] > -1.05]  # drop the X-band boom and disc (the star-tracker stub stays)
    found, _ = symmetries_of_points(p, 0.3, asset.keypoints_rest)
    assert [s.name for s in found] == ["180 deg about body x"]
    names = asset.keypoint_names
    swaps = {(names[i], names[j]) for i, j in found[0].keypoint_swaps}
    assert len(swaps) == 8
    assert ("body_mx_my_mz", "body_mx_py_pz") in swaps and ("panel_py_tip_mz", "panel_my_tip_pz") in swaps


def test_pixels_to_metres():
    assert pixels_to_metres(3, 70.0, 1000.0) == pytest.approx(0.21)
