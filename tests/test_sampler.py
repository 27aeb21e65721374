"""Statistical and geometric tests of the CPD pose sampler (as Mitsuba tests its samplers against densities)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from cpdgen.config import load_config
from cpdgen.dataset import DatasetPlan
from cpdgen.sampling import sun_tracking_angles, truncnorm_ppf

N = 20000


@pytest.fixture(scope="module")
def cpd(root):
    cfg = load_config(root / "configs/cpd.yaml", ["dataset.frames=20000", "dataset.splits={train: 1.0}"])
    plan = DatasetPlan.from_config(cfg)
    return cfg, plan, plan.sampler.sample(np.arange(N))


def test_distance_is_the_truncated_normal(cpd):
    cfg, _, b = cpd
    d = cfg.pose.distance
    a, bb = (d.min_m - d.mean_m) / d.sigma_m, (d.max_m - d.mean_m) / d.sigma_m
    res = stats.kstest(b.distance_m, stats.truncnorm(a, bb, loc=d.mean_m, scale=d.sigma_m).cdf)
    assert res.pvalue > 1e-3, res
    assert b.distance_m.min() >= 36.0 and b.distance_m.max() <= 70.0
    np.testing.assert_allclose(np.linalg.norm(b.t_cam_body_m, axis=1), b.distance_m, rtol=1e-13)


def test_truncnorm_ppf_matches_scipy_in_both_tails():
    u = np.linspace(0.001, 0.999, 999)
    for mean, sigma, lo, hi in [(36, 10, 36, 70), (0, 1, -1, 2), (0, 1, 3, 5), (10, 2, 0, 11)]:
        ref = stats.truncnorm((lo - mean) / sigma, (hi - mean) / sigma, loc=mean, scale=sigma).ppf(u)
        np.testing.assert_allclose(truncnorm_ppf(u, mean, sigma, lo, hi), ref, rtol=1e-9, atol=1e-9)


def test_attitude_is_haar_uniform(cpd):
    """Haar measure on SO(3): rotation angle has density (1 - cos w)/pi on [0, pi]; the image of any fixed
    vector is uniform on the sphere (chi-square on equal-area bins); the rotation axis is uniform."""
    _, _, b = cpd
    rot = Rotation.from_matrix(b.R_cam_from_body)
    w = rot.magnitude()
    # CDF of the angle: (w - sin w) / pi
    assert stats.kstest(w, lambda x: (x - np.sin(x)) / np.pi).pvalue > 1e-3
    for v in (np.array([0, 0, 1.0]), np.array([1.0, 0, 0])):
        img = b.R_cam_from_body @ v
        z_bins = np.clip(((img[:, 2] + 1) / 2 * 8).astype(int), 0, 7)  # equal-area bands (Archimedes)
        phi_bins = np.clip(((np.arctan2(img[:, 1], img[:, 0]) + np.pi) / (2 * np.pi) * 8).astype(int), 0, 7)
        counts = np.bincount(z_bins * 8 + phi_bins, minlength=64)
        assert stats.chisquare(counts).pvalue > 1e-3
    axis = rot.as_rotvec() / w[:, None]
    assert stats.kstest(axis[:, 2], stats.uniform(-1, 2).cdf).pvalue > 1e-3
    # quaternions written with q0 >= 0, unit norm
    assert (b.q_vbs2tango[:, 0] >= 0).all()
    np.testing.assert_allclose(np.linalg.norm(b.q_vbs2tango, axis=1), 1.0, atol=1e-12)


def test_every_frame_in_frame(cpd):
    cfg, plan, b = cpd
    assert b.fits_in_frame.all()
    assert b.keypoints_in_frame.all()
    m = cfg.pose.offset.margin_px
    cam = plan.camera
    assert (b.keypoints_px[..., 0] >= m - 0.5).all() and (b.keypoints_px[..., 0] <= cam.width - 0.5 - m).all()
    assert (b.keypoints_px[..., 1] >= m - 0.5).all() and (b.keypoints_px[..., 1] <= cam.height - 0.5 - m).all()
    # keypoints written = projection of the posed keypoints
    np.testing.assert_allclose(cam.project(b.keypoints_body, b.R_cam_from_body, b.t_cam_body_m), b.keypoints_px)


def test_offsets_are_centred_and_uncorrelated(cpd):
    cfg, plan, b = cpd
    off = b.offset_px / np.array([plan.camera.width, plan.camera.height])
    assert abs(off[:, 0].mean()) < 0.01 and abs(off[:, 1].mean()) < 0.01
    assert abs(np.corrcoef(off.T)[0, 1]) < 0.03
    # truncated normal: spread at most the configured sigma
    assert off[:, 0].std() <= cfg.pose.offset.sigma_frac[0] * 1.02


def test_sun_angle_constraints_hold_on_every_frame(cpd):
    cfg, _, b = cpd
    lo, hi = cfg.illumination.sun_target_camera_deg
    assert (b.sun_target_camera_deg >= lo - 1e-9).all() and (b.sun_target_camera_deg <= hi + 1e-9).all()
    lo, hi = cfg.illumination.sun_target_earth_deg
    assert (b.sun_target_earth_deg >= lo - 1e-9).all() and (b.sun_target_earth_deg <= hi + 1e-9).all()
    assert not b.eclipsed.any()  # eclipse action: reject
    # recompute the angles from the vectors
    cam_dir = -b.t_cam_body_m / np.linalg.norm(b.t_cam_body_m, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(np.sum(cam_dir * b.sun_cam, axis=1), -1, 1)))
    np.testing.assert_allclose(ang, b.sun_target_camera_deg, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(b.sun_cam, axis=1), 1, atol=1e-12)
    # body-frame sun is the same vector
    np.testing.assert_allclose(np.einsum("fij,fj->fi", b.R_cam_from_body, b.sun_body), b.sun_cam, atol=1e-12)


def test_sun_direction_is_uniform_within_the_constraints(cpd):
    """Without an Earth constraint binding, the cosine of the sun-camera angle is uniform on its zone."""
    _, _, b = cpd
    c = np.cos(np.radians(b.sun_target_camera_deg))
    # The Earth constraints remove a part of the zone; compare against the accepted set's own region is hard,
    # so test the lower half of the cosine range for uniformity, where the Earth constraints rarely bind.
    sel = c > 0.5
    u = (c[sel] - 0.5) / 0.5
    assert stats.kstest(u, "uniform").pvalue > 1e-4


def test_eclipse_flagging_and_geometry(root):
    cfg = load_config(
        root / "configs/cpd.yaml",
        [
            "dataset.frames=4000",
            "dataset.splits={train: 1.0}",
            "illumination.eclipse.action=flag",
            "illumination.sun_target_earth_deg=[0, 180]",
            "illumination.sun_target_camera_deg=[0, 180]",
        ],
    )
    plan = DatasetPlan.from_config(cfg)
    b = plan.sampler.sample(np.arange(4000))
    R_orbit = (cfg.earth.radius_km + cfg.earth.altitude_km) * 1e3
    # Umbra: the sun is behind the Earth within its angular radius, as seen from the target
    ang = b.sun_target_earth_deg
    half = np.degrees(np.arcsin(cfg.earth.radius_km * 1e3 / R_orbit))
    assert b.eclipsed.any()
    assert (ang[b.eclipsed] <= half + 1e-6).all()
    assert not b.eclipsed[ang > half + 0.3].any()
    # the fraction eclipsed ~ the solid angle of the Earth's disc: (1 - cos half) / 2
    assert b.eclipsed.mean() == pytest.approx((1 - np.cos(np.radians(half))) / 2, abs=0.03)


def test_panel_angle_is_optimal(cpd):
    """No other hinge angle gives a smaller sun incidence angle than the written one."""
    _, plan, b = cpd
    axes, _, normals = plan.asset.hinge_arrays()
    grid = np.radians(np.arange(-180, 180, 0.25))
    for j in range(len(axes)):
        a, n0 = axes[j], normals[j]
        # n(theta) . s for all grid angles (Rodrigues)
        s = b.sun_body[:2000]
        cos_best = np.cos(np.radians(b.panel_incidence_deg[:2000, j]))
        ns = (
            np.cos(grid)[None] * (s @ n0)[:, None]
            + np.sin(grid)[None] * (s @ np.cross(a, n0))[:, None]
            + ((a @ n0) * (s @ a))[:, None] * (1 - np.cos(grid))[None]
        )
        assert (ns.max(axis=1) <= cos_best + 1e-9).all()
        # and the written incidence is the angle of the written hinge angle
        th = b.panel_angles_rad[:2000, j]
        n_th = np.cos(th)[:, None] * n0 + np.sin(th)[:, None] * np.cross(a, n0)
        np.testing.assert_allclose(np.sum(n_th * s, axis=1), cos_best, atol=1e-9)


def test_sun_tracking_degenerate_and_known_case():
    a = np.array([[0, 1.0, 0]])
    n0 = np.array([[-1.0, 0, 0]])
    # sun along -x: angle 0; along +z: rotating -x about +y by theta gives (-cos, 0, sin): theta = +90 deg
    sun = np.array([[-1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]])
    th = sun_tracking_angles(sun, a, n0)
    np.testing.assert_allclose(th[:, 0], [0.0, np.pi / 2, 0.0], atol=1e-12)


def test_earth_geometry(cpd):
    cfg, plan, b = cpd
    R_orbit = (cfg.earth.radius_km + cfg.earth.altitude_km) * 1e3
    np.testing.assert_allclose(np.linalg.norm(b.earth_centre_cam_m - b.t_cam_body_m, axis=1), R_orbit, rtol=1e-12)
    # The sub-target point of the Earth frame maps to the direction Earth centre -> target
    lat, lon = np.radians(b.subpoint_lat_lon_deg.T)
    up_e = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=1)
    np.testing.assert_allclose(np.einsum("fij,fj->fi", b.R_cam_from_earth, up_e), -b.nadir_cam, atol=1e-12)
    det = np.linalg.det(b.R_cam_from_earth)
    np.testing.assert_allclose(det, 1.0, atol=1e-12)
    # uniform nadir: Earth in view in a sizeable fraction, not all; in-view agrees with coverage sampling
    frac_in_view = b.earth_in_view.mean()
    assert 0.2 < frac_in_view < 0.8
    assert (b.earth_fraction[~b.earth_in_view] == 0).all()
    # sub-point latitude area-uniform: sin(lat) uniform
    assert stats.kstest(np.sin(lat), stats.uniform(-1, 2).cdf).pvalue > 1e-3


def test_bounding_sphere_constraint(root):
    cfg = load_config(
        root / "configs/cpd.yaml",
        ["dataset.frames=3000", "dataset.splits={train: 1.0}", "pose.offset.constraint=bounding_sphere"],
    )
    plan = DatasetPlan.from_config(cfg)
    b = plan.sampler.sample(np.arange(3000))
    assert b.fits_in_frame.all() and b.keypoints_in_frame.all()
    # the whole sphere's image is in frame: check points on the sphere's silhouette direction
    rho = plan.asset.bounding_radius_m
    cam = plan.camera
    for v in ([1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]):
        p = b.t_cam_body_m + rho * np.asarray(v, dtype=float)
        assert cam.in_frame(cam.project_cam(p), cfg.pose.offset.margin_px).all()
