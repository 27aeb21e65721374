"""SPEC2019 / SPEC2021 against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from cpdgen.metrics import pose_errors, spec_score


def test_identical_poses_score_zero_and_sign_agnostic():
    q = np.array([0.5, 0.5, 0.5, 0.5])
    e = pose_errors(-q, [0, 0, 10], q, [0, 0, 10])
    assert spec_score(e, "spec2019") == 0.0 and spec_score(e, "spec2021") == 0.0


def test_hand_computed_rotation_and_translation():
    # 10 degrees about z: q = [cos 5deg, 0, 0, sin 5deg]; e_q = 10 deg = 0.174533 rad
    h = np.radians(5)
    e = pose_errors([np.cos(h), 0, 0, np.sin(h)], [0.3, 0.4, 10], [1, 0, 0, 0], [0, 0, 10])
    assert e.e_q_deg[0] == pytest.approx(10.0, abs=1e-9)
    assert e.e_t_m[0] == pytest.approx(0.5) and e.e_t_norm[0] == pytest.approx(0.05)
    assert spec_score(e, "spec2019") == pytest.approx(np.radians(10) + 0.05)
    assert spec_score(e, "spec2021") == pytest.approx(np.radians(10) + 0.05)


def test_spec2021_thresholds():
    h = np.radians(0.16 / 2)  # 0.16 deg < 0.169: set to 0
    e = pose_errors([np.cos(h), np.sin(h), 0, 0], [0, 0.02, 10], [1, 0, 0, 0], [0, 0, 10])  # e_t = 0.002 < 2.173e-3
    assert spec_score(e, "spec2021") == 0.0
    assert spec_score(e, "spec2019") == pytest.approx(np.radians(0.16) + 0.002)
    h = np.radians(0.18 / 2)
    e = pose_errors([np.cos(h), np.sin(h), 0, 0], [0, 0.03, 10], [1, 0, 0, 0], [0, 0, 10])
    assert spec_score(e, "spec2021") == pytest.approx(np.radians(0.18) + 0.003)


def test_mean_over_images_and_summary():
    e = pose_errors(
        [[1, 0, 0, 0], [1, 0, 0, 0]], [[0, 0, 10], [0, 0, 11]], [[1, 0, 0, 0], [1, 0, 0, 0]], [[0, 0, 10], [0, 0, 10]]
    )
    assert spec_score(e, "spec2019") == pytest.approx(0.05)
    s = e.summary()
    assert s["e_t_m_mean"] == pytest.approx(0.5) and s["e_t_m_std"] == pytest.approx(0.5) and s["n"] == 2
    assert s["e_t_m_median"] == pytest.approx(0.5) and s["spec2019_median"] == pytest.approx(0.05)
    assert s["e_q_deg_median"] == 0.0 and s["e_q_below_10deg"] == 1.0
    h = np.radians(20.0 / 2)  # one image 20 deg off, one exact: half of them below 10 deg
    s = pose_errors(
        [[np.cos(h), np.sin(h), 0, 0], [1, 0, 0, 0]], [[0, 0, 10]] * 2, [[1, 0, 0, 0]] * 2, [[0, 0, 10]] * 2
    )
    assert s.summary()["e_q_below_10deg"] == 0.5 and s.summary()["e_q_deg_median"] == pytest.approx(10.0)
    with pytest.raises(ValueError):
        spec_score(e, "spec2030")
