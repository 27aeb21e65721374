"""Malformed configs: each gives a precise message naming the file, the dotted key, the value and what is
allowed; exit status 2; nothing is written."""

from __future__ import annotations

import pytest
import yaml

from cpdgen.cli import main
from cpdgen.config import SCHEMA_VERSION, load_config, schema_reference

BASE = {"schema_version": 1, "dataset": {"frames": 10, "splits": {"train": 1.0}}, "scene": {"name": "deep_space"}}


def _merge(base, patch):
    out = dict(base)
    for k, v in patch.items():
        nested = isinstance(v, dict) and isinstance(out.get(k), dict) and k != "splits"
        out[k] = _merge(out[k], v) if nested else v
    return out


CASES = [
    # (id, patch or raw text, cli extra args, expected fragments of the message)
    ("unknown-top-key", {"datset": {}}, [], ["datset: unknown key (did you mean 'dataset'?)", "expected one of:"]),
    ("unknown-nested-key", {"dataset": {"frams": 3}}, [], ["dataset.frams: unknown key (did you mean 'frames'?)"]),
    ("frames-negative", {"dataset": {"frames": -5}}, [], ["dataset.frames: got -5; expected integer >= 1"]),
    ("frames-float", {"dataset": {"frames": 2.5}}, [], ["dataset.frames: got 2.5; expected integer"]),
    ("frames-string", {"dataset": {"frames": "many"}}, [], ["dataset.frames: got 'many'; expected integer"]),
    ("seed-negative", {"dataset": {"seed": -1}}, [], ["dataset.seed: got -1; expected integer >= 0"]),
    (
        "splits-sum",
        {"dataset": {"splits": {"train": 3, "test": 3}}},
        [],
        [
            "dataset.splits: got sizes {'train': 3, 'test': 3} summing to 6; expected non-negative integers summing to "
            "dataset.frames = 10"
        ],
    ),
    (
        "splits-fractions",
        {"dataset": {"splits": {"train": 0.5, "test": 0.2}}},
        [],
        ["dataset.splits: got fractions", "summing to 0.7"],
    ),
    ("splits-not-mapping", {"dataset": {"splits": [1, 2]}}, [], ["dataset.splits: got [1, 2]; expected mapping"]),
    (
        "camera-preset",
        {"camera": {"preset": "speedpls"}},
        [],
        ["camera.preset: got 'speedpls'; expected one of 'speed', 'speedplus', 'custom' (did you mean 'speedplus'?)"],
    ),
    (
        "custom-missing",
        {"camera": {"preset": "custom", "width": 100}},
        [],
        ["camera.height: missing; required when preset is 'custom'", "camera.pixel_pitch_um: missing"],
    ),
    (
        "dist-length",
        {"camera": {"dist_coeffs": [0.1, 0.2]}},
        [],
        ["camera.dist_coeffs: got [0.1, 0.2]; expected a list of exactly 5 values"],
    ),
    ("width-too-small", {"camera": {"width": 4}}, [], ["camera.width: got 4; expected integer >= 8"]),
    (
        "distance-order",
        {"pose": {"distance": {"min_m": 50, "max_m": 40}}},
        [],
        ["pose.distance.max_m: got 40; expected a value greater than min_m = 50"],
    ),
    ("sigma-zero", {"pose": {"distance": {"sigma_m": 0}}}, [], ["pose.distance.sigma_m: got 0.0; expected number > 0"]),
    (
        "offset-constraint",
        {"pose": {"offset": {"constraint": "sphere"}}},
        [],
        ["pose.offset.constraint: got 'sphere'; expected one of 'keypoints', 'bounding_sphere', 'none'"],
    ),
    (
        "correlation-range",
        {"pose": {"offset": {"correlation": 1.0}}},
        [],
        ["pose.offset.correlation: got 1.0; expected number >= -0.99 and <= 0.99"],
    ),
    (
        "sun-range-order",
        {"illumination": {"sun_target_camera_deg": [90, 10]}},
        [],
        ["illumination.sun_target_camera_deg: got [90.0, 10.0]; expected [min, max] with 0 <= min <= max <= 180"],
    ),
    (
        "sun-range-length",
        {"illumination": {"sun_target_earth_deg": [10]}},
        [],
        ["illumination.sun_target_earth_deg: got [10]; expected a list of exactly 2 values"],
    ),
    (
        "eclipse-model",
        {"illumination": {"eclipse": {"model": "shadow"}}},
        [],
        ["illumination.eclipse.model: got 'shadow'; expected one of 'none', 'cylinder', 'cone'"],
    ),
    (
        "bool-type",
        {"postprocess": {"grayscale": "yes"}},
        [],
        ["postprocess.grayscale: got 'yes'; expected true or false"],
    ),
    (
        "noise-range",
        {"postprocess": {"noise": {"sigma": 2}}},
        [],
        ["postprocess.noise.sigma: got 2.0; expected number >= 0 and <= 1"],
    ),
    ("layout", {"output": {"layout": "coco"}}, [], ["output.layout: got 'coco'; expected one of 'speedplus', 'speed'"]),
    ("schema-version", {"schema_version": 7}, [], ["schema_version: got 7; this cpdgen reads schema version 1"]),
    ("section-not-mapping", {"pose": 5}, [], ["pose: got 5; expected a mapping with keys distance, offset, attitude"]),
    ("unknown-asset", {"target": {"asset": "hubble"}}, [], ["asset file not found; expected an asset name"]),
    ("unknown-scene", {"scene": {"name": "moon"}}, [], ["moon.yaml: scene not found; expected one of:"]),
    (
        "speed-layout-split-names",
        {"output": {"layout": "speed"}, "dataset": {"splits": {"val": 1.0}}},
        [],
        ["dataset.splits: got split names ['val']; the speed layout has train, test, real and real_test"],
    ),
    (
        "nan",
        {"pose": {"distance": {"mean_m": float("nan")}}},
        [],
        ["pose.distance.mean_m: got nan; expected a finite number"],
    ),
    ("set-unknown", {}, ["--set", "render.sampels=4"], ["render.sampels: unknown key (did you mean 'samples'?)"]),
    ("set-bad-value", {}, ["--set", "render.samples=[1"], ["--set: render.samples: value '[1' is not valid YAML"]),
    ("set-not-kv", {}, ["--set", "render.samples"], ["--set: render.samples: expected dotted.key=value"]),
    ("set-into-scalar", {}, ["--set", "dataset.frames.x=1"], ["--set: dataset.frames.x: 'frames' is not a mapping"]),
    ("frames-arg", {}, ["--frames", "5:99"], ["--frames: got '5:99'; expected 0 <= a <= b <= dataset.frames = 10"]),
    ("missing-schema-version", "dataset: {frames: 3}\n", [], ["schema_version: missing required key"]),
    ("not-yaml", "dataset: [frames: 3\n", [], ["not valid YAML"]),
    ("top-level-list", "- 1\n- 2\n", [], ["expected a mapping at the top level, got list"]),
]


@pytest.mark.parametrize("case_id,patch,extra,fragments", CASES, ids=[c[0] for c in CASES])
def test_malformed_config(tmp_path, capsys, case_id, patch, extra, fragments):
    path = tmp_path / f"{case_id}.yaml"
    if isinstance(patch, str):
        path.write_text(patch)
    else:
        path.write_text(yaml.safe_dump(_merge(BASE, patch), sort_keys=False))
    out = tmp_path / "out"
    code = main(["sample", str(path), "--out", str(out), *extra])
    err = capsys.readouterr().err
    assert code == 2, err
    for frag in fragments:
        assert frag in err, f"{frag!r} not in:\n{err}"
    if not case_id.startswith(("set-", "frames-arg", "unknown-asset", "unknown-scene")):
        assert str(path) in err  # the message names the file
    assert not out.exists(), "nothing may be written on bad input"


def test_all_errors_reported_at_once(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(_merge(BASE, {"dataset": {"frames": 0, "seed": -3}, "render": {"samples": 0}})))
    with pytest.raises(Exception) as ei:
        load_config(path)
    keys = [k for _, k, _ in ei.value.errors]
    assert keys == ["dataset.frames", "dataset.seed", "render.samples"]


def test_missing_file(tmp_path, capsys):
    assert main(["sample", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "o")]) == 2
    assert "nope.yaml: file not found" in capsys.readouterr().err


def test_shipped_configs_are_valid(root):
    for name in ("cpd", "speed", "demo"):
        cfg = load_config(root / f"configs/{name}.yaml")
        assert cfg.schema_version == SCHEMA_VERSION


def test_config_objects_are_frozen(root):
    import dataclasses

    cfg = load_config(root / "configs/demo.yaml")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.dataset.frames = 3
    with pytest.raises(TypeError):
        cfg.dataset.splits["train"] = 0.5


def test_schema_doc_is_generated_and_current(root):
    """docs/config_schema.md is generated from the typed schema (`cpdgen schema --out docs/config_schema.md`)."""
    assert (root / "docs/config_schema.md").read_text() == schema_reference()


def test_overrides_apply(root):
    cfg = load_config(
        root / "configs/demo.yaml",
        [
            "dataset.frames=500",
            "dataset.seed=7",
            "render.samples=32",
            "pose.distance={mean_m: 40.0, sigma_m: 5.0, min_m: 36, max_m: 70}",
        ],
    )
    assert cfg.dataset.frames == 500 and cfg.render.samples == 32 and cfg.pose.distance.mean_m == 40.0


def test_exponent_floats_without_sign_are_numbers(root):
    """PyYAML (YAML 1.1) reads `2.0e5` as a string; cpdgen reads it as the number it is."""
    cfg = load_config(root / "configs/demo.yaml", ["illumination.irradiance_w_m2=1.361e3"])
    assert cfg.illumination.irradiance_w_m2 == 1361.0
