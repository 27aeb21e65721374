"""`import cpdgen` stays light and side-effect free; the pure core never imports a renderer or a framework."""

from __future__ import annotations

import subprocess
import sys

HEAVY = ("bpy", "mitsuba", "drjit", "tensorflow", "torch", "ray", "matplotlib", "trimesh", "OpenEXR")


def _loaded_after(code: str) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-c", f"{code}\nimport sys\nprint(','.join(m for m in {HEAVY!r} if m in sys.modules))"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert out.stderr == "", out.stderr
    return [m for m in out.stdout.strip().split(",") if m]


def test_import_cpdgen_is_light():
    assert _loaded_after("import cpdgen") == []


def test_core_modules_import_no_renderer():
    core = (
        "config",
        "schema",
        "rng",
        "conventions",
        "camera",
        "sampling",
        "labels",
        "dataset",
        "frame",
        "assets",
        "scenes",
        "metrics",
        "postprocess",
        "pixel_labels",
        "pipeline",
        "verify",
        "launch",
        "cli",
        "backends",
        "preview",
        "report",
        "export",
        "mesh",
    )
    assert _loaded_after("\n".join(f"import cpdgen.{m}" for m in core)) == []


def test_cli_help_is_fast_and_complete():
    out = subprocess.run([sys.executable, "-m", "cpdgen.cli", "--help"], capture_output=True, text=True, check=True)
    for cmd in (
        "sample",
        "render",
        "merge",
        "postprocess",
        "preview",
        "verify",
        "export",
        "stats",
        "launch",
        "slurm",
        "status",
        "schema",
    ):
        assert cmd in out.stdout
